"""Recording: the bytes a device sends, written to a ``.usig`` file as they come.

A :class:`Recorder` writes exactly the bytes it is given, but only in whole
*segments* (everything up to and including a ``0x00`` delimiter): the bytes of
a frame still in flight are held in memory until its delimiter arrives. Every
segment goes straight to the operating system (unbuffered file, optionally
``os.fsync``), so a crash or ``SIGKILL`` loses at most the frame in flight and
the file always ends on a frame boundary and decodes cleanly.

Typical use, as the raw-bytes tap of a live port::

    with Recorder("run.usig") as rec, SerialSource(port, on_bytes=rec.write) as src:
        ...
"""

from __future__ import annotations

import os
import threading
from types import TracebackType
from typing import Self

from ..errors import ParameterError
from .decoder import DecodeStats, StreamDecoder, decode_bytes
from .errors import RecordingError, RecordingExistsError
from .frame import AnnotationFrame, CaptureFrame, Frame, encode_frame

__all__ = ["Recorder"]


class Recorder:
    """Write a byte stream of frames to ``path``, segment by segment.

    ``overwrite=False`` refuses an existing file (:class:`RecordingExistsError`).
    ``fsync=True`` also forces each segment to the disk (survives a power cut,
    costs a disk sync per frame). ``max_captures=N`` stops recording after the
    N-th capture and the annotation that immediately follows it, if any;
    :attr:`complete` then turns True and later bytes are ignored.

    :meth:`write` is thread-safe. A partial frame still buffered at
    :meth:`close` is not written (it would only decode as a truncated frame).
    """

    def __init__(
        self,
        path: str | os.PathLike[str],
        *,
        overwrite: bool = False,
        fsync: bool = False,
        max_captures: int | None = None,
        max_frame_bytes: int | None = None,
    ) -> None:
        if max_captures is not None and (
            isinstance(max_captures, bool) or not isinstance(max_captures, int) or max_captures < 1
        ):
            raise ParameterError(
                f"max_captures must be a positive int or None, got {max_captures!r}"
            )
        self._path = os.fspath(path)
        self._decoder = StreamDecoder(max_frame_bytes=max_frame_bytes)
        try:
            self._file = open(self._path, "wb" if overwrite else "xb", buffering=0)
        except FileExistsError:
            raise RecordingExistsError(
                f"{self._path} exists; refusing to overwrite it (use --overwrite)"
            ) from None
        except OSError as exc:
            raise RecordingError(
                f"cannot create recording {self._path}: {exc.strerror or exc}"
            ) from None
        self._fsync = bool(fsync)
        self._max_captures = max_captures
        self._lock = threading.Lock()
        self._tail = bytearray()
        self._bytes_written = 0
        self._bytes_ignored = 0
        self._last_capture_seq: int | None = None
        self._complete = False
        self._closed = False

    @property
    def path(self) -> str:
        return self._path

    @property
    def bytes_written(self) -> int:
        return self._bytes_written

    @property
    def captures_written(self) -> int:
        with self._lock:
            return self._decoder.stats.captures

    @property
    def bytes_ignored(self) -> int:
        """Bytes not written: after :attr:`complete`, or the partial frame at close."""
        return self._bytes_ignored

    @property
    def complete(self) -> bool:
        """True once ``max_captures`` captures (and a trailing annotation) are written."""
        return self._complete

    @property
    def closed(self) -> bool:
        return self._closed

    @property
    def stats(self) -> DecodeStats:
        """Decoder statistics of the bytes written so far (what the file holds)."""
        with self._lock:
            return self._decoder.stats

    def write(self, chunk: bytes | bytearray | memoryview) -> None:
        """Record ``chunk``; whole segments are written, the rest is held."""
        data = bytes(chunk)
        with self._lock:
            if self._closed:
                raise RecordingError(f"recording {self._path} is closed")
            if self._complete:
                self._bytes_ignored += len(data)
                return
            start = 0
            while (idx := data.find(0, start)) >= 0:
                if self._tail:
                    self._tail += data[start : idx + 1]
                    segment = bytes(self._tail)
                    self._tail.clear()
                else:
                    segment = data[start : idx + 1]
                start = idx + 1
                if not self._accept(segment):
                    self._complete = True
                    self._bytes_ignored += len(segment) + len(data) - start
                    return
                self._emit(segment)
                if self._complete:
                    self._bytes_ignored += len(data) - start
                    return
            self._tail += data[start:]
            if len(self._tail) > self._decoder.max_frame_bytes:
                # garbage without delimiters: keep memory bounded, keep the bytes
                segment = bytes(self._tail)
                self._tail.clear()
                self._emit(segment)

    def write_frame(self, frame: Frame) -> None:
        """Encode ``frame`` and :meth:`write` it."""
        self.write(encode_frame(frame))

    def close(self) -> None:
        """Close the file (idempotent); a partial frame in flight is dropped."""
        with self._lock:
            if self._closed:
                return
            self._closed = True
            self._bytes_ignored += len(self._tail)
            self._tail.clear()
            self._file.close()

    def __enter__(self) -> Self:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()

    # ------------------------------------------------------------------ internals

    def _accept(self, segment: bytes) -> bool:
        """Whether ``segment`` fits under ``max_captures``; may set :attr:`complete`."""
        limit = self._max_captures
        if limit is None:
            return True
        if self._decoder.stats.captures < limit:
            return True
        # the limit is reached: only the annotation of the last capture may follow
        frames, _ = decode_bytes(segment)
        if frames and isinstance(frames[0], AnnotationFrame):
            if frames[0].seq == self._last_capture_seq:
                self._complete = True
                return True
        return False

    def _emit(self, segment: bytes) -> None:
        try:
            view = memoryview(segment)
            while view:
                written = self._file.write(view)
                view = view[written or 0 :]
            if self._fsync:
                os.fsync(self._file.fileno())
        except OSError as exc:
            raise RecordingError(
                f"cannot write recording {self._path}: {exc.strerror or exc}"
            ) from None
        self._bytes_written += len(segment)
        for frame in self._decoder.feed(segment):
            if isinstance(frame, CaptureFrame):
                self._last_capture_seq = frame.seq
