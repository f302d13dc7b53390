"""Headless Chromium's resident memory while a viser page gets one kind of update many times.

    python benchmarks/bench_browser_memory.py METHOD [--rate 10] [--minutes 4]

A viser server (viser only, none of the viewer) with one element, a headless Chromium
(Playwright, /usr/bin/chromium, as the viewer's tests and soak) on its page, and
``rate`` updates a second of that element for ``minutes``; every 10 s the resident
memory of the browser's processes (the Playwright driver and Chromium's, summed over
the process tree, as bench_track_viewer.py) is printed. At the end a garbage collection
is forced through the DevTools protocol (HeapProfiler.collectGarbage) and the memory
sampled again: memory a GC gives back was only waiting for one.

Issue 12's soak saw Chromium grow ~50 MB a minute under the tracking viewer (a match
map and an orientation map image, 400 x 330, about once a second each, and the LoS
sphere, a GLB of a subdivision-5 icosphere). METHOD is one of:

* ``gui-png``, ``gui-jpeg``: ``gui.add_image(format=...)``, ``handle.image = new pixels``
  (the viewer's maps); ``gui-png-same``: the same pixels each time (what skipping an
  unchanged update saves); ``gui-png-tab``: the image in a tab that is not shown.
* ``html-png``: a data-URL ``<img>`` in ``gui.add_html``, its content replaced.
* ``scene-png``: the scene's ``add_image`` (a textured plane), ``.image = ...``.
* ``glb``: ``scene.add_glb`` of the LoS sphere (a subdivision-5 icosphere, vertex
  colours), ``glb_data = new colours`` (the viewer's sphere).
* ``mesh-scale``: one fixed ``add_mesh_simple`` icosphere, only its ``scale`` changed.
* ``mesh-verts``: the same mesh, its vertices and faces replaced (a new geometry, as
  the LoS sphere's, cut by the walls at each radius).
* ``points-colors``: a point cloud of the icosphere's vertices, only its colours changed.
* ``uplot``: ``gui.add_uplot`` of three series, ``data = new values`` (the viewer's
  signature plot, redrawn with every pose update).
* ``label-text``: a scene label, its text and position changed (the viewer's mode labels).
* ``points-resize``, ``lines-resize``: a point cloud, line segments, a new count each time
  (the image sources, the reflection paths, the trail).
* ``markdown``: six ``gui.add_markdown`` texts with a 12-row table, new content each time
  (the viewer's status lines and arrival table).
* ``none``: the page with nothing updated (the baseline).
"""

from __future__ import annotations

import argparse
import base64
import io
import os
import sys
import time

import numpy as np
from bench_track_viewer import ARGS, CHROMIUM, by_kind, descendants, free_port, rss_of
from playwright.sync_api import sync_playwright

#: distinct PNG images cycled through (encoding one takes ~0.1-0.3 s, too slow for 10/s)
POOL = 60

METHODS = ("gui-png", "gui-jpeg", "gui-png-same", "gui-png-tab", "html-png", "scene-png",
           "glb", "mesh-scale", "mesh-verts", "points-colors", "uplot", "label-text",
           "points-resize", "lines-resize", "markdown", "none")
#: points per series of the ``uplot`` method (the viewer's signature plot: about this many)
UPLOT_POINTS = 1500


#: the images' size (H, W): the viewer's maps; ``--size`` changes it
SIZE = [330, 400]


def picture(k: int, h: int | None = None, w: int | None = None) -> np.ndarray:
    """A figure-like RGB image (H, W, 3) uint8 that differs with ``k``: a smooth field,
    a moving mark and a frame (a PNG of about the match map's size in bytes)."""
    h = SIZE[0] if h is None else h
    w = SIZE[1] if w is None else w
    y, x = np.mgrid[0:h, 0:w].astype(np.float32)
    f = np.sin(x / 37.0 + 0.3 * k) * np.cos(y / 23.0 - 0.2 * k)
    rgb = np.stack([127 + 120 * f, 127 - 100 * f, 200 - 50 * np.abs(f)], axis=-1)
    img = np.clip(rgb, 0, 255).astype(np.uint8)
    cy, cx = (k * 7) % (h - 20), (k * 13) % (w - 20)
    img[cy:cy + 20, cx:cx + 20] = (255, 255, 255)
    img[:, :3] = img[:, -3:] = img[:3] = img[-3:] = 0
    return img


def png_bytes(img: np.ndarray) -> bytes:
    from PIL import Image

    with io.BytesIO() as buf:
        Image.fromarray(img).save(buf, format="PNG")
        return buf.getvalue()


def make_updater(server: object, method: str):  # noqa: ANN201 - a closure per method
    import viser

    from workbench.app import state

    assert isinstance(server, viser.ViserServer)
    gui, sc = server.gui, server.scene
    if method.startswith("gui-png") or method == "gui-jpeg":
        fmt = "jpeg" if method == "gui-jpeg" else "png"
        if method == "gui-png-tab":
            tabs = gui.add_tab_group()
            tabs.add_tab("shown").__enter__()
            gui.add_markdown("the tab shown")
            with tabs.add_tab("hidden"):
                h = gui.add_image(picture(0), label="map", format=fmt)
        else:
            h = gui.add_image(picture(0), label="map", format=fmt)
        if method == "gui-png-same" or fmt == "jpeg":
            same = picture(0)

            def up(k: int) -> None:
                h.image = same if method == "gui-png-same" else picture(k)
            return up
        pool = [png_bytes(picture(k)) for k in range(POOL)]  # encoding is too slow per update

        def up_png(k: int) -> None:
            h._data = pool[k % POOL]  # what ``h.image = ...`` assigns, pre-encoded
        return up_png
    if method == "html-png":
        pool_html = [base64.b64encode(png_bytes(picture(k))).decode() for k in range(POOL)]

        def html(k: int) -> str:
            return (f'<img src="data:image/png;base64,{pool_html[k % POOL]}" width="400" '
                    f'height="330">')
        hh = gui.add_html(html(1))

        def up(k: int) -> None:
            hh.content = html(k)
        return up
    if method == "scene-png":
        hs = sc.add_image("/img", picture(0), render_width=1.0, render_height=0.8,
                          format="png")

        pool_scene = [png_bytes(picture(k)) for k in range(POOL)]

        def up(k: int) -> None:
            hs._data = pool_scene[k % POOL]  # what ``hs.image = ...`` assigns, pre-encoded
        return up
    v, f = state.unit_icosphere(5)
    rng = np.random.default_rng(0)
    if method == "glb":
        hg = sc.add_glb("/sphere", state.mesh_glb(v, f, rng.integers(0, 255, v.shape)))

        def up(k: int) -> None:
            hg.glb_data = state.mesh_glb(v * (1 + 0.01 * (k % 10)), f,
                                         rng.integers(0, 255, v.shape))
        return up
    if method == "mesh-scale":
        hm = sc.add_mesh_simple("/sphere", v, f, color=(200, 200, 210))

        def up(k: int) -> None:
            hm.scale = 1.0 + 0.01 * (k % 10)
        return up
    if method == "mesh-verts":
        hv = sc.add_mesh_simple("/sphere", v, f, color=(200, 200, 210))

        def up(k: int) -> None:  # a new geometry each time, as the clipped sphere's
            keep = f[: len(f) - 10 * (k % 50)]
            hv.faces = keep.astype(np.uint32)
            hv.vertices = (v * (1.0 + 0.01 * (k % 10))).astype(np.float32)
        return up
    if method == "points-colors":
        hp = sc.add_point_cloud("/sphere", v.astype(np.float32),
                                rng.integers(0, 255, v.shape).astype(np.uint8), point_size=0.02)

        def up(k: int) -> None:
            hp.colors = rng.integers(0, 255, v.shape).astype(np.uint8)
        return up
    if method == "uplot":
        import viser.uplot

        x = np.linspace(0.0, 10.0, UPLOT_POINTS)
        hu = gui.add_uplot((x, np.zeros_like(x), np.zeros_like(x)),
                           (viser.uplot.Series(label="d (m)"),
                            viser.uplot.Series(label="measured", stroke="#444444", width=1.5),
                            viser.uplot.Series(label="predicted", stroke="#d62728", width=1.5)),
                           title="signature", aspect=1.6,
                           scales={"x": viser.uplot.Scale(time=False, auto=True)})

        def up(k: int) -> None:
            hu.data = (x, np.sin(x * 3 + 0.1 * k), np.cos(x * 2 - 0.1 * k))
        return up
    if method == "label-text":
        hl = sc.add_label("/label", "alternative 1 (+0.00)", position=(0.0, 0.0, 1.0))

        def up(k: int) -> None:  # the viewer's mode labels: new text, new place
            hl.text = f"alternative {k % 4} ({0.01 * (k % 97):+.2f})"
            hl.position = (0.01 * (k % 50), 0.0, 1.0)
        return up
    if method == "points-resize":
        hr = sc.add_point_cloud("/pts", np.zeros((1, 3), np.float32), (255, 0, 0),
                                point_size=0.03)

        def up(k: int) -> None:  # the image sources / alternatives: a new count each time
            n = 5 + k % 40
            hr.points = rng.random((n, 3)).astype(np.float32)
        return up
    if method == "lines-resize":
        hn = sc.add_line_segments("/lines", np.zeros((1, 2, 3)), (0, 0, 0), line_width=2.0)

        def up(k: int) -> None:  # the reflection paths / the trail: a new count each time
            n = 6 + k % 30
            hn.points = rng.random((n, 2, 3)).astype(np.float32)
            hn.colors = rng.integers(0, 255, (n, 2, 3)).astype(np.uint8)
        return up
    if method == "markdown":
        hd = [gui.add_markdown("") for _ in range(6)]

        def up(k: int) -> None:  # the viewer's status lines and arrival table, per capture
            rows = "\n".join(f"| {i} | {1.0 + 0.37 * i + 0.001 * k:.3f} | {0.5 / (1 + i):.3f} |"
                             for i in range(12))
            for j, h in enumerate(hd):
                h.content = (f"**capture {k}: OK** estimate ({0.001 * k:.3f}, 1.2, 1.3) m, "
                             f"match value {-0.01 * (k % 100):.3f}  \nline {j}\n\n"
                             "| # | d (m) | a |\n|---|---|---|\n" + rows)
        return up
    if method == "none":
        return lambda k: None
    raise SystemExit(f"unknown method {method!r}: one of {', '.join(METHODS)}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("method", choices=METHODS)
    ap.add_argument("--rate", type=float, default=10.0, help="updates a second")
    ap.add_argument("--minutes", type=float, default=4.0)
    ap.add_argument("--size", type=int, nargs=2, default=SIZE, metavar=("H", "W"),
                    help="the images' height and width (default: the maps', 330 400)")
    a = ap.parse_args()
    SIZE[:] = a.size
    import viser

    port = free_port()
    server = viser.ViserServer(host="127.0.0.1", port=port, verbose=False)
    up = make_updater(server, a.method)
    me = os.getpid()
    samples: list[tuple[float, float, int, dict[str, float]]] = []  # (t, MB, updates, by kind)
    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, headless=True, args=ARGS)
        page = browser.new_page(viewport={"width": 1400, "height": 850})
        page.goto(f"http://127.0.0.1:{port}")
        page.wait_for_selector('canvas[data-engine^="three.js"]', timeout=120_000)
        time.sleep(3.0)
        cdp = page.context.new_cdp_session(page)
        t0 = time.perf_counter()
        k, next_sample, period = 0, 0.0, 1.0 / a.rate
        while (now := time.perf_counter() - t0) < 60.0 * a.minutes:
            if now >= next_sample:
                pids = descendants(me)
                samples.append((now, rss_of(pids), k, by_kind(pids)))
                print(f"  {now:5.0f} s: {k:5d} updates, browser {samples[-1][1]:.0f} MB ("
                      + ", ".join(f"{kk} {vv:.0f}" for kk, vv in sorted(samples[-1][3].items()))
                      + ")", file=sys.stderr, flush=True)
                next_sample += 10.0
            k += 1
            up(k)
            time.sleep(max(0.0, t0 + k * period - time.perf_counter()))
        time.sleep(2.0)
        end = rss_of(descendants(me))
        kinds = by_kind(descendants(me))
        heap = cdp.send("Runtime.getHeapUsage")
        cdp.send("HeapProfiler.collectGarbage")
        time.sleep(5.0)
        after_gc = rss_of(descendants(me))
        alive = page.evaluate("1 + 1") == 2
        browser.close()
    server.stop()
    i1 = min(range(len(samples)), key=lambda i: abs(samples[i][0] - 60.0))
    n_after = k - samples[i1][2]
    growth = end - samples[i1][1]
    half = min(range(len(samples)), key=lambda i: abs(samples[i][0] - samples[-1][0] / 2 - 30))
    print(f"{a.method} ({SIZE[0]} x {SIZE[1]} px): {k} updates at {a.rate:g}/s over "
          f"{a.minutes:g} min; browser "
          f"{samples[0][1]:.0f} MB at the start, {samples[i1][1]:.0f} MB at 60 s, "
          f"{samples[half][1]:.0f} MB at {samples[half][0]:.0f} s, {end:.0f} MB at the end "
          f"({growth:+.0f} MB after the first minute, {1e3 * growth / max(n_after, 1):+.0f} kB "
          f"per update), {after_gc:.0f} MB after a forced GC; JS heap "
          f"{heap['usedSize'] / 2**20:.1f} MB; the page up: {alive}; at the end by process: "
          + ", ".join(f"{kk} {vv:.0f} MB ({vv - samples[i1][3].get(kk, 0.0):+.0f})"
                      for kk, vv in sorted(kinds.items())))
    chrome = sum(vv for kk, vv in kinds.items() if kk != "node")
    chrome1 = sum(vv for kk, vv in samples[i1][3].items() if kk != "node")
    print(f"  Chromium alone (without the Playwright driver): {chrome1:.0f} MB at 60 s, "
          f"{chrome:.0f} MB at the end: {chrome - chrome1:+.0f} MB, "
          f"{1e3 * (chrome - chrome1) / max(n_after, 1):+.0f} kB per update")


if __name__ == "__main__":
    main()
