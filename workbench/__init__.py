"""workbench: ultrasonic 3D positioning with a single base station.

After Dijk, van Berkel, Aarts and van Loenen, "Ultrasonic 3D Position
Estimation Using a Single Base Station" (EUSAI 2003). Layers, imports pointing
one way: cli -> match, capture -> dsp -> physics -> scene.

The public API is this module: ``import workbench as wb`` gives

- scenes: :func:`load_scene`, :class:`Scene`;
- the model: :class:`Synthesiser` makes :class:`Capture` objects (samples and
  the truth they were made from);
- the locator: :class:`Locator`, :class:`LocateOptions`, :class:`LocateResult`;
- captures from outside: :func:`read_usig` (a ``.usig`` recording),
  :class:`Recorder`, and the live sources :class:`SerialSource`,
  :class:`ReplaySource` and :class:`EmulatorSource` (all
  :class:`CaptureSource`), with :class:`Emulator`, the device stand-in;
- the receiver's orientation (paper section 4.4): :class:`ImuOrientation`
  (a device's IMU reading, as a capture carries it), :class:`ImuModel` (an
  emulated IMU), the axis geometry :func:`axis_from_quaternion`,
  :func:`quaternion_from_axis`, :func:`angle_deg` and
  :func:`random_axis_in_cone`, and the match value over axes
  :func:`orientation_map` (an :class:`AxisMap`) and :func:`match_over_axes`;
- the errors: :class:`WorkbenchError` and its subclasses.

The names are loaded on first use (module ``__getattr__``), so
``import workbench`` itself imports nothing heavy: numba, scipy and the serial
port load with the first name that needs them, and the viewer never does.

Examples
--------
>>> import workbench as wb
>>> scene = wb.load_scene("dijk2003-office")
>>> cap = wb.Synthesiser(scene).capture([2.6, 1.7, 1.27], snr_db=30.0, seed=1)
>>> res = wb.Locator(scene).locate(cap.samples, t0_s=cap.t0_s)
>>> res.status, cap.error_m(res.position_m) < 0.02
('ok', True)
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

__version__ = "0.1.0"

#: public name -> module that defines it (imported on first access)
_EXPORTS: dict[str, str] = {
    "Scene": "workbench.scene",
    "load_scene": "workbench.scene",
    "Capture": "workbench.physics.synthesiser",
    "Synthesiser": "workbench.physics.synthesiser",
    "Locator": "workbench.match",
    "LocateOptions": "workbench.match",
    "LocateResult": "workbench.match",
    "read_usig": "workbench.capture",
    "Recorder": "workbench.capture",
    "CaptureFrame": "workbench.capture",
    "AnnotationFrame": "workbench.capture",
    "CaptureSource": "workbench.capture",
    "SerialSource": "workbench.capture",
    "ReplaySource": "workbench.capture",
    "Emulator": "workbench.device",
    "EmulatorSource": "workbench.device",
    "WorkbenchError": "workbench.errors",
    "ParameterError": "workbench.errors",
    "SceneError": "workbench.errors",
    "CaptureError": "workbench.capture",
    "ImuOrientation": "workbench.capture",
    "ImuModel": "workbench.device.imu",
    "axis_from_quaternion": "workbench.physics.orientation",
    "quaternion_from_axis": "workbench.physics.orientation",
    "angle_deg": "workbench.physics.orientation",
    "random_axis_in_cone": "workbench.physics.orientation",
    "orientation_map": "workbench.match.axis_map",
    "match_over_axes": "workbench.match.axis_map",
    "AxisMap": "workbench.match.axis_map",
    "track_calibrated": "workbench.track.calibrated",
}

__all__ = [
    "__version__",
    "Scene", "load_scene",
    "Capture", "Synthesiser",
    "Locator", "LocateOptions", "LocateResult",
    "read_usig", "Recorder", "CaptureFrame", "AnnotationFrame",
    "CaptureSource", "SerialSource", "ReplaySource", "Emulator", "EmulatorSource",
    "WorkbenchError", "ParameterError", "SceneError", "CaptureError",
    "ImuOrientation", "ImuModel", "axis_from_quaternion", "quaternion_from_axis", "angle_deg",
    "random_axis_in_cone", "orientation_map", "match_over_axes", "AxisMap",
    "track_calibrated",
]

if TYPE_CHECKING:  # for type checkers and IDEs; at run time __getattr__ loads these
    from .capture import (
        AnnotationFrame,
        CaptureError,
        CaptureFrame,
        CaptureSource,
        ImuOrientation,
        Recorder,
        ReplaySource,
        SerialSource,
        read_usig,
    )
    from .device import Emulator, EmulatorSource
    from .device.imu import ImuModel
    from .errors import ParameterError, SceneError, WorkbenchError
    from .match import LocateOptions, LocateResult, Locator
    from .match.axis_map import AxisMap, match_over_axes, orientation_map
    from .physics.orientation import (
        angle_deg,
        axis_from_quaternion,
        quaternion_from_axis,
        random_axis_in_cone,
    )
    from .physics.synthesiser import Capture, Synthesiser
    from .scene import Scene, load_scene
    from .track.calibrated import track_calibrated


def __getattr__(name: str) -> Any:
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module 'workbench' has no attribute {name!r}")
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value  # later look-ups skip __getattr__
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))
