"""Soak of the viewer with tracking on: a pty at 10 Hz into ``workbench view``'s Viewer, a
headless Chromium connected (issue 12, deliverable 4, the viewer's half).

    python benchmarks/bench_track_viewer.py [--minutes 10] [--seed 1201] [--tab NAME]

Captures of the foreign simulator (pyroomacoustics' image sources: a walk at about
0.8 m/s through issue 12's mismatched office, as bench_track_live.py makes them),
each after its truth annotation, are encoded as USIG frames and written to a real
pseudo-terminal at 10 Hz by a writer thread (the walk's 200 captures again and again
with increasing sequence numbers: the receiver jumps back to the walk's start every
20 s, a re-acquisition). The viewer reads the other side (SerialSource, as
``workbench view --serial PORT``), tracks every capture it takes (the tracker of
``workbench locate --track``) and draws it, trail, ellipsoid and prediction
included, while Chromium (Playwright, /usr/bin/chromium, software WebGL) renders
the page.

Reported: captures written, received by the viewer, answered (tracked: every capture
goes through the tracker, in order, app/figure_worker.py's CaptureQueue), drawn (the
figures, coalesced on their own thread: the LoS sphere at most every 0.25 s, the match
map every 1 s, the orientation map every 10 s for a known axis), skipped by the viewer
(a backlog of more than a minute drops its oldest), dropped by the source's queue and
lost on the link; the tracked status words; the accuracy of the answers; per capture the
time of the capture path (tracking and its numbers, wall clock and the thread's CPU) and
the latency from the source thread's post to the end of its tracking; the figures' times;
resident memory of this process (the viewer) and of the browser's processes, sampled
every 10 s, and their growth after the first minute; the browser's split into
Chromium's own processes (renderer, GPU, ...: what a user's browser has) and the
Playwright driver (node: the harness, which grows with the bytes sent over the
websocket, benchmarks/results/browser_memory.txt); the map images sent and those not
sent because unchanged (app/images.py). The last lines say whether the targets (none
dropped, the viewer's and Chromium's memory growth under 50 MB) are met.
``--tab NAME`` clicks that tab of the panel first ("Match map": its map shown, the
worst case for the browser's image cache; by default the first tab, where neither map
is painted).
"""

from __future__ import annotations

import argparse
import os
import socket
import sys
import threading
import time
import tty
from pathlib import Path

import numpy as np
from bench_track_live import rss_mb, walk_captures
from playwright.sync_api import sync_playwright

from workbench.app.viewer import Viewer
from workbench.capture import AnnotationFrame, CaptureFrame, SerialSource, encode_frame

CHROMIUM = "/usr/bin/chromium"
ARGS = ["--no-sandbox", "--disable-gpu", "--disable-background-networking",
        "--disable-component-update", "--disable-sync", "--no-first-run"]


class TimedViewer(Viewer):
    """The viewer, timing each capture's path (tracking + its numbers) and keeping its error."""

    def __init__(self, *args: object, **kw: object) -> None:
        super().__init__(*args, **kw)  # type: ignore[arg-type]
        self.ms: list[float] = []
        self.cpu_ms: list[float] = []  # CPU time of the runner's thread (load-independent)
        self.err: list[float] = []

    def on_capture(self, frame: CaptureFrame, annotation: AnnotationFrame | None) -> None:
        t, c = time.perf_counter(), time.thread_time()
        super().on_capture(frame, annotation)
        self.ms.append((time.perf_counter() - t) * 1e3)
        self.cpu_ms.append((time.thread_time() - c) * 1e3)
        cv = self.last_capture
        ok = cv is not None and cv.error_m is not None and cv.result.status == "ok"
        self.err.append(float(cv.error_m) if ok and cv is not None and cv.error_m is not None
                        else np.inf)


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def descendants(pid: int) -> list[int]:
    """Every process below ``pid`` (the Playwright driver and Chromium's processes)."""
    children: dict[int, list[int]] = {}
    for d in Path("/proc").iterdir():
        if not d.name.isdigit():
            continue
        try:
            ppid = int((d / "stat").read_text().rsplit(")", 1)[1].split()[1])
        except (OSError, IndexError, ValueError):
            continue
        children.setdefault(ppid, []).append(int(d.name))
    out, todo = [], [pid]
    while todo:
        for c in children.get(todo.pop(), []):
            out.append(c)
            todo.append(c)
    return out


def rss_of(pids: list[int]) -> float:
    total = 0.0
    for p in pids:
        try:
            for line in Path(f"/proc/{p}/status").read_text().splitlines():
                if line.startswith("VmRSS:"):
                    total += int(line.split()[1]) / 1024.0
        except OSError:
            pass
    return total


def by_kind(pids: list[int]) -> dict[str, float]:
    """Resident memory (MB) of the browser's processes by kind: Chromium's ``renderer``,
    ``gpu-process``, ``utility``, ``zygote``, ``browser`` (its main process), and ``node``
    (the Playwright driver, which a user's browser does not have)."""
    out: dict[str, float] = {}
    for p in pids:
        try:
            cmd = Path(f"/proc/{p}/cmdline").read_bytes().replace(b"\0", b" ").decode()
        except OSError:
            continue
        words = cmd.split()
        if not words:
            continue
        kinds = [w.split("=", 1)[1] for w in words if w.startswith("--type=")]
        kind = kinds[0] if kinds else ("browser" if "chrom" in words[0]
                                       else os.path.basename(words[0]))
        out[kind] = out.get(kind, 0.0) + rss_of([p])
    return out


def chromium_mb(kinds: dict[str, float]) -> float:
    """Chromium's own processes (every kind but the Playwright driver)."""
    return sum(v for k, v in kinds.items() if k != "node")


def thread_cpu_s() -> dict[str, float]:
    """CPU time (s) of this process's Python threads by name, and of the whole process."""
    tick = os.sysconf("SC_CLK_TCK")

    def cpu(stat: Path) -> float:
        f = stat.read_text().rsplit(")", 1)[1].split()
        return (int(f[11]) + int(f[12])) / tick  # utime + stime

    out: dict[str, float] = {}
    for t in threading.enumerate():
        try:
            out[t.name] = out.get(t.name, 0.0) + cpu(Path(f"/proc/self/task/{t.native_id}/stat"))
        except (OSError, TypeError):
            pass
    out["(process)"] = cpu(Path("/proc/self/stat"))
    return out


def run(seed: int, minutes: float, tab: str | None = None) -> None:
    scene, path, caps = walk_captures(seed, 200)
    n = len(caps)
    master, slave = os.openpty()
    tty.setraw(slave)
    src = SerialSource(os.ttyname(slave))
    viewer = TimedViewer(scene, source=src, source_kind="serial", port=free_port(), track=True)
    viewer.start()
    total = int(round(minutes * 60 * 10))
    stop = threading.Event()
    sent = [0]

    def writer() -> None:
        t_next = time.perf_counter()
        for k in range(total):
            if stop.is_set():
                return
            c = caps[k % n]
            data = encode_frame(AnnotationFrame(seq=k, data={"truth_m": path[k % n].tolist()}))
            data += encode_frame(CaptureFrame(seq=k, sample_rate_hz=int(c.sample_rate_hz),
                                              t0_ns=int(round(c.t0_s * 1e9)),
                                              samples=c.samples))
            view = memoryview(data)
            while view and not stop.is_set():
                view = view[os.write(master, view):]
            sent[0] = k + 1
            t_next += 0.1
            time.sleep(max(0.0, t_next - time.perf_counter()))

    rss: list[tuple[float, float, float, dict[str, float]]] = []  # (t, viewer, browser, kinds)
    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, headless=True, args=ARGS)
        page = browser.new_page(viewport={"width": 1400, "height": 850})
        page.goto(viewer.url)
        page.wait_for_selector('canvas[data-engine^="three.js"]', timeout=120_000)
        if tab is not None:
            page.get_by_role("tab", name=tab).click()
        t_wait = time.monotonic()
        while viewer.clients == 0 and time.monotonic() - t_wait < 60:
            time.sleep(0.2)
        # compile the locator's kernels before the clock starts (first capture: ~10 s)
        viewer.on_capture(CaptureFrame(seq=0, sample_rate_hz=int(caps[0].sample_rate_hz),
                                       t0_ns=int(round(caps[0].t0_s * 1e9)),
                                       samples=caps[0].samples), None)
        viewer.ms.clear()
        viewer.cpu_ms.clear()
        viewer.err.clear()
        viewer.wait_idle(60)
        assert viewer.tracking is not None and viewer.capture_queue is not None
        queue = viewer.capture_queue
        viewer.tracking.set_enabled(True)  # a new track for the run
        viewer.tracking.stats.words.clear()
        tracked0 = viewer.tracking.stats.tracked
        th = threading.Thread(target=writer, daemon=True, name="bench-writer")
        cpu0 = thread_cpu_s()
        t0 = time.perf_counter()
        th.start()
        me = os.getpid()
        next_sample = 10.0
        while th.is_alive():
            th.join(0.5)
            now = time.perf_counter() - t0
            if now >= next_sample:
                pids = descendants(me)
                rss.append((now, rss_mb(), rss_of(pids), by_kind(pids)))
                next_sample += 10.0
                if len(rss) % 6 == 0:
                    print(f"  {now / 60:.1f} min: {sent[0]} written, "
                          f"{viewer.tracking.stats.tracked - tracked0} tracked, backlog "
                          f"{len(queue)}, viewer {rss[-1][1]:.0f} MB, "
                          f"browser {rss[-1][2]:.0f} MB (Chromium {chromium_mb(rss[-1][3]):.0f}, driver "
                          f"{rss[-1][3].get('node', 0.0):.0f})", file=sys.stderr, flush=True)
        time.sleep(1.0)
        t_last, n_last = time.monotonic(), queue.handled
        while len(queue) and time.monotonic() - t_last < 30:  # the backlog, to its end
            time.sleep(0.2)
            if queue.handled != n_last:
                t_last, n_last = time.monotonic(), queue.handled
        viewer.wait_idle(60)
        t_run = time.perf_counter() - t0
        cpu1 = thread_cpu_s()
        shown = page.locator('canvas[data-engine^="three.js"]').count() > 0
        page.close()
        browser.close()
    stop.set()
    st = src.stats
    tr = viewer.tracking
    trail = len(tr.trail)
    drawn = dict(viewer.figures.drawn) if viewer.figures is not None else {}
    slots = {"match map": viewer.panels.heatmap if viewer.panels is not None else None,
             "orientation map": getattr(viewer.orientation, "map_slot", None)}
    images = ", ".join(f"{k} {v.sent} sent, {v.skipped} unchanged (not sent)"
                       for k, v in slots.items() if v is not None)
    fig_s = ({k: np.array(v) for k, v in viewer.figures.seconds.items()}
             if viewer.figures is not None else {})
    viewer.stop()
    os.close(master)
    m = np.array(viewer.ms)
    c = np.array(viewer.cpu_ms)
    e = np.array(viewer.err)
    lat = np.array(queue.latency_s) * 1e3
    ok = np.isfinite(e)
    answered = tr.stats.tracked - tracked0
    skipped = viewer.captures_skipped
    dropped = (skipped + st.dropped_captures + st.decoder.seq_gaps
               + viewer.captures_without_client + (sent[0] - queue.received))
    print(f"viewer soak seed {seed}, {minutes:g} min at 10 Hz: written {sent[0]}, received by "
          f"the viewer {queue.received}, answered (tracked) {answered}, drawn: sphere "
          f"{drawn.get('sphere', 0)}, match map {drawn.get('match map', 0)}, orientation map "
          f"{drawn.get('orientation map', 0)}; the page still up: {shown}")
    print(f"  images to the browser (app/images.py): {images}")
    print(f"  dropped {dropped}: skipped by the viewer {skipped}, by the source's queue "
          f"{st.dropped_captures}, lost on the link {st.decoder.seq_gaps}, without a browser "
          f"{viewer.captures_without_client}; longest backlog {queue.max_seen} captures")
    words = ", ".join(f"{k} {v}" for k, v in sorted(tr.stats.words.items()))
    print(f"  tracked status: {words}; trail {trail} points at the end")
    if ok.any():
        print(f"  accuracy of the answers: ok {ok.sum()} of {len(e)} ({100 * ok.mean():.1f} %), "
              f"median {np.median(e) * 100:.2f} cm, p90 {np.quantile(e, 0.9, method='higher') * 100:.2f} cm "
              "(not ok counts as a miss)")
    if m.size:
        print(f"  time per capture on the capture path (tracking + its numbers): p50 "
              f"{np.median(m):.1f} ms, p99 {np.percentile(m, 99):.1f} ms, max {m.max():.1f} ms "
              f"(wall clock); CPU time of the thread p50 {np.median(c):.1f} ms, p99 "
              f"{np.percentile(c, 99):.1f} ms")
    if lat.size:
        print(f"  latency per capture (source thread's post to tracked): p50 {np.median(lat):.1f} ms, "
              f"p99 {np.percentile(lat, 99):.1f} ms, max {lat.max():.1f} ms")
    if fig_s:
        print("  figures (their own thread, wall clock p50 / p99): " + ", ".join(
            f"{k} {np.median(v) * 1e3:.0f} / {np.percentile(v, 99) * 1e3:.0f} ms"
            for k, v in sorted(fig_s.items())))
    by = {k: v - cpu0.get(k, 0.0) for k, v in cpu1.items()}
    proc = by.pop("(process)")
    top = sorted(by.items(), key=lambda kv: -kv[1])[:6]
    print(f"  CPU of the viewer's process over the {t_run:.0f} s run: {proc:.0f} s "
          f"({100 * proc / t_run:.0f} % of one core), {1e3 * proc / max(answered, 1):.0f} ms per "
          "capture; by thread: " + ", ".join(f"{k} {v:.0f} s" for k, v in top))
    growth = browser_growth = None
    if rss:
        k1 = min(5, len(rss) - 1)  # the sample at 60 s
        growth = rss[-1][1] - rss[k1][1]
        print(f"  resident memory, viewer: {rss[0][1]:.0f} MB at {rss[0][0]:.0f} s, "
              f"{rss[k1][1]:.0f} MB at {rss[k1][0]:.0f} s, {rss[-1][1]:.0f} MB at the end: "
              f"growth after the first minute {growth:+.1f} MB")
        print(f"  resident memory, browser (Playwright driver + Chromium): {rss[0][2]:.0f} MB, "
              f"{rss[k1][2]:.0f} MB, {rss[-1][2]:.0f} MB: growth {rss[-1][2] - rss[k1][2]:+.1f} MB")
        c0, c1, c2 = (chromium_mb(r[3]) for r in (rss[0], rss[k1], rss[-1]))
        d0, d1, d2 = (r[3].get("node", 0.0) for r in (rss[0], rss[k1], rss[-1]))
        browser_growth = c2 - c1
        print(f"    of it Chromium alone (renderer, GPU and other processes): {c0:.0f} MB, "
              f"{c1:.0f} MB, {c2:.0f} MB: growth {browser_growth:+.1f} MB; the Playwright driver "
              f"(node, the test harness, not a user's browser): {d0:.0f} MB, {d1:.0f} MB, "
              f"{d2:.0f} MB: growth {d2 - d1:+.1f} MB")
        print("    by process at the end (growth after the first minute): " + ", ".join(
            f"{k} {v:.0f} MB ({v - rss[k1][3].get(k, 0.0):+.0f})"
            for k, v in sorted(rss[-1][3].items())))
    none_dropped = dropped == 0 and answered == sent[0] == total
    print(f"  target none dropped: {'MET' if none_dropped else 'NOT MET'} ({answered} of "
          f"{sent[0]} written tracked, {total} to write)")
    if lat.size:
        keeps = float(np.percentile(lat, 99)) < 1000.0
        print(f"  live (ours, not the issue's): the viewer keeps up, latency p99 under 1 s: "
              f"{'MET' if keeps else 'NOT MET'} ({np.percentile(lat, 99):.0f} ms; the captures "
              "behind were tracked late, none lost)")
    if browser_growth is None or minutes < 2:
        print("  target browser (Chromium) memory growth under 50 MB: NOT MEASURED")
    else:
        print(f"  target browser (Chromium) memory growth under 50 MB: "
              f"{'MET' if browser_growth < 50 else 'NOT MET'} ({browser_growth:+.1f} MB after the "
              f"first minute, tab shown: {tab or 'the first'})")
    if growth is None or minutes < 2:
        print("  target viewer memory growth under 50 MB: NOT MEASURED (needs 2 minutes or more)")
    else:
        print(f"  target viewer memory growth under 50 MB: {'MET' if growth < 50 else 'NOT MET'} "
              f"({growth:+.1f} MB after the first minute)")


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--tab", default=None,
                    help="click this tab of the panel first (e.g. 'Match map': its image shown)")
    ap.add_argument("--minutes", type=float, default=10.0)
    ap.add_argument("--seed", type=int, default=1201)
    a = ap.parse_args()
    load = os.getloadavg()
    print(f"# viewer soak: a pty at 10 Hz into the tracking viewer with headless Chromium "
          f"({os.cpu_count()} cores, load average {load[0]:.1f} {load[1]:.1f} {load[2]:.1f} at "
          f"the start, NUMBA_NUM_THREADS={os.environ.get('NUMBA_NUM_THREADS', 'unset')}); "
          "foreign simulator, mismatched office, walk at 0.8 m/s", flush=True)
    run(a.seed, a.minutes, a.tab)
    load = os.getloadavg()
    print(f"# load average at the end {load[0]:.1f} {load[1]:.1f} {load[2]:.1f}")


if __name__ == "__main__":
    main()
