"""The capture layer: the wire format, its decoder, live ports, recordings and replay.

It knows bytes and frames, nothing of physics. This file is the public API.
"""

from .decoder import DEFAULT_MAX_FRAME_BYTES as DEFAULT_MAX_FRAME_BYTES
from .decoder import DecodeStats as DecodeStats
from .decoder import StreamDecoder as StreamDecoder
from .decoder import decode_bytes as decode_bytes
from .decoder import read_usig as read_usig
from .errors import CaptureError as CaptureError
from .errors import FrameError as FrameError
from .errors import PortError as PortError
from .errors import RecordingError as RecordingError
from .errors import RecordingExistsError as RecordingExistsError
from .frame import AnnotationFrame as AnnotationFrame
from .frame import CaptureFrame as CaptureFrame
from .frame import Frame as Frame
from .frame import ImuOrientation as ImuOrientation
from .frame import encode_annotation as encode_annotation
from .frame import encode_capture as encode_capture
from .frame import encode_frame as encode_frame
from .recorder import Recorder as Recorder
from .replay import NoCaptureError as NoCaptureError
from .replay import ReplaySource as ReplaySource
from .replay import describe_stats as describe_stats
from .replay import open_recording as open_recording
from .serial_source import SerialSource as SerialSource
from .source import CaptureSource as CaptureSource
from .source import FrameQueue as FrameQueue
from .source import SourceState as SourceState
from .source import SourceStats as SourceStats
from .source import paired as paired
