"""The viewer's map images are sent to the browser only when their pixels change.

A browser keeps the decoded bitmap of every image it showed, up to a cache of about
1200 images, 650 MB of 400 x 330 maps (benchmarks/results/browser_memory.txt), so an
unchanged map must not be sent again (app/images.py). A real viser server, no browser:
what would be sent is what the handle is assigned. The viewer's own check (an unchanged
map is not resent) is in test_viewer_server.py, beside the viewer fixture it uses.
"""

from __future__ import annotations

import socket

import numpy as np
import viser

from workbench.app.images import ImageSlot


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def test_an_image_slot_assigns_only_new_pixels() -> None:
    server = viser.ViserServer(host="127.0.0.1", port=free_port(), verbose=False)
    try:
        first = np.full((33, 40, 3), 150, np.uint8)
        h = server.gui.add_image(first, format="png")
        slot = ImageSlot(h)
        data0 = h._data  # the encoded PNG the page has
        same = first.copy()
        assert not slot.show(same)  # equal pixels, another array: not sent
        assert h.image is first and h._data is data0
        other = first.copy()
        other[5, 7] = (0, 0, 0)  # one pixel differs
        assert slot.show(other)
        np.testing.assert_array_equal(h.image, other)
        assert h._data != data0
        other[5, 7] = (1, 2, 3)  # the caller changes its array afterwards ...
        assert slot.show(other)  # ... and it is new pixels again (the slot kept a copy)
        assert not slot.show(other.copy())
        bigger = np.full((34, 40, 3), 150, np.uint8)
        assert slot.show(bigger)  # another shape
        assert (slot.sent, slot.skipped) == (3, 2)
    finally:
        server.stop()
