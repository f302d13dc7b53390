"""The viewer's GUI images, sent to the browser only when their pixels change.

Each new image a page *shows* costs the browser its decoded bitmap: Chromium keeps
the decodes of painted images in a cache of its own (for a 400 x 330 map about
0.5 MB each) and frees them only when that cache is full, at about 1200-1300 images,
some 650 MB of such maps (measured,
``benchmarks/bench_browser_memory.py``, ``benchmarks/results/browser_memory.txt``). An
image in a tab that is not shown is not painted and costs nothing; geometry
updates (the LoS sphere's GLB) do not grow Chromium either. So the viewer sends a
map only when its pixels differ from those the page has: a repaint of the same
capture, a paused replay or a figure drawn again with the same inputs sends
nothing (and is not encoded as PNG, 0.1-0.3 s of the figure thread).

:class:`ImageSlot` wraps a viser ``GuiImageHandle``; ``slot.show(pixels)`` is the
assignment ``handle.image = pixels`` when the pixels are new.
"""

from __future__ import annotations

import threading
from typing import Any

import numpy as np

__all__ = ["ImageSlot"]


class ImageSlot:
    """A GUI image handle assigned only when its pixels change.

    ``show(image)`` compares ``image`` (H, W, 3) uint8 with the pixels last assigned
    (shape and every value) and assigns ``handle.image`` only when they differ;
    returns whether it did. ``sent`` and ``skipped`` count the two cases (tests and
    the soak benchmark). Thread-safe: the figure thread and a repaint may both show.
    """

    def __init__(self, handle: Any) -> None:
        self.handle = handle
        self.sent = 0
        self.skipped = 0
        self._lock = threading.Lock()
        self._last: np.ndarray | None = np.array(handle.image, copy=True)

    def show(self, image: np.ndarray) -> bool:
        img = np.asarray(image)
        with self._lock:
            if (self._last is not None and self._last.shape == img.shape
                    and np.array_equal(self._last, img)):
                self.skipped += 1
                return False
            self._last = np.array(img, copy=True)
            self.sent += 1
            self.handle.image = img  # under the lock: the page's last image is _last
        return True
