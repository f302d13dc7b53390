"""The device emulator: synthesised captures, in-process or on a pseudo-terminal.

This file is the public API.
"""

from .emulator import Emulator as Emulator
from .emulator import EmulatorSource as EmulatorSource
from .errors import DeviceError as DeviceError
from .errors import EmulatorError as EmulatorError
from .errors import PathFileError as PathFileError
from .path import ReceiverPath as ReceiverPath
from .path import load_path as load_path
from .path import parse_path as parse_path
