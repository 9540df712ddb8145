"""Landmark detection benchmark: time per 640x480 frame and subpixel accuracy.

Frames: the thesis poses (Tables 3.1-3.5, 5 distances x 4 groups) rendered by
``sim.camera`` with blur 0.7 px and noise 2 grey levels.  Figures, each against
baselines measured in the same run on the same frames:

* ``detect``: :func:`host.localizer.detect.detect_markers` (goal < 3 ms per frame of
  CPU time on one core, the median of the timing rounds, with the spread printed);
* ``detect (numpy reference)``: the same with ``native=False`` (per-blob refinement in
  numpy / OpenCV instead of the C kernel);
* ``detect+identify``: plus :func:`host.localizer.identify.identify`;
* where the time goes: each stage of ``detect_markers`` timed alone;
* baseline ``SimpleBlobDetector``: ``cv2.SimpleBlobDetector`` with default parameters;
* baseline ``contours+moments``: Otsu threshold, ``findContours``, centroid of each
  contour's moments;
* accuracy: RMS distance of matched centres (within 2 px) to the projected marker
  centres, and the fraction of the 36 markers found;
* renderer: time per frame of ``sim.camera.render.render``.

    python -m bench.bench_detect [--quick]
"""
from __future__ import annotations

import argparse
import sys
import time

import cv2
import numpy as np

from mrobot_common import cliargs

from host.localizer import thesis_data
from host.localizer.board import THESIS_BOARD as B
from host.localizer import gn_native
from host.localizer.detect import (DetectParams, _binarise, _candidates, _components, _gray,
                                   _refine_native, Detections, detect_markers)
from host.localizer.identify import identify
from host.localizer.intrinsics import THESIS_INTRINSICS as I
from sim.camera.render import board_target, pose_from_axis, project_world, render


def contours_moments(gray):
    _, b = cv2.threshold(gray, 0, 255, cv2.THRESH_BINARY_INV | cv2.THRESH_OTSU)
    cs, _ = cv2.findContours(b, cv2.RETR_LIST, cv2.CHAIN_APPROX_NONE)
    out = []
    for c in cs:
        m = cv2.moments(c)
        if m["m00"] > 3:
            out.append((m["m10"] / m["m00"], m["m01"] / m["m00"]))
    return np.array(out).reshape(-1, 2)


def blob_detector():
    det = cv2.SimpleBlobDetector_create()
    return lambda gray: np.array([k.pt for k in det.detect(gray)]).reshape(-1, 2)


def accuracy(found, truth):
    if len(found) == 0:
        return float("nan"), 0.0
    d = np.linalg.norm(truth[:, None] - found[None], axis=2).min(axis=1)
    ok = d < 2.0
    return (float(np.sqrt(np.mean(d[ok] ** 2))) if ok.any() else float("nan")), float(ok.mean())


def timed(fn, frames, repeats):
    """(best wall ms, best CPU ms, median CPU ms, max CPU ms) per frame over ``repeats``
    rounds; CPU time is less disturbed by a shared machine."""
    wall, cpu = [], []
    for _ in range(repeats):
        t0, c0 = time.perf_counter(), time.process_time()
        for f in frames:
            fn(f)
        wall.append((time.perf_counter() - t0) / len(frames) * 1e3)
        cpu.append((time.process_time() - c0) / len(frames) * 1e3)
    return min(wall), min(cpu), float(np.median(cpu)), max(cpu)


def stages(frames, repeats):
    """CPU ms per frame of each stage of detect_markers, timed alone (median of rounds)."""
    p = DetectParams()
    fn = gn_native.kernel()
    grays = [_gray(f) for f in frames]
    bins = [_binarise(g, p) for g in grays]
    comps = [_components(b) for b in bins]
    cands = [_candidates(c[2], g.shape, p) for c, g in zip(comps, grays)]
    it = {}

    def run(name, f):
        it[name] = timed(f, list(range(len(frames))), repeats)[2]
    run("input checks", lambda i: _gray(frames[i]))
    run("adaptive threshold", lambda i: _binarise(grays[i], p))
    run("connected components (BBDT)", lambda i: _components(bins[i]))
    run("pre-filter", lambda i: _candidates(comps[i][2], grays[i].shape, p))
    if fn is not None:
        run("blob refinement (C)", lambda i: _refine_native(fn, grays[i], comps[i][1],
                                                             comps[i][2], cands[i], p,
                                                             Detections()))
    return it, float(np.mean([len(c) for c in cands]))


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m bench.bench_detect", description=__doc__.splitlines()[0])
    p.add_argument("--quick", action="store_true")
    p.add_argument("--threads", type=cliargs.int_range(1, 64), default=1,
                   help="OpenCV worker threads (default 1: the time of one core per frame; "
                        "with more, CPU time also counts the workers' overhead)")
    a = p.parse_args(argv)
    cv2.setNumThreads(a.threads)
    groups = (1, 4) if a.quick else (1, 3, 6, 10)
    repeats = 2 if a.quick else 5
    target = board_target()
    W = B.world(B.marker_ids())
    frames, truths = [], []
    t0 = time.perf_counter()
    for d in thesis_data.DISTANCES:
        for g in groups:
            _, pos, ax = thesis_data.POSES[d][g - 1]
            pose = pose_from_axis(pos, ax)
            frames.append(render(target, I, pose, blur_sigma=0.7, noise_sigma=2.0, rng=g))
            truths.append(project_world(I, pose, W))
    render_ms = (time.perf_counter() - t0) / len(frames) * 1e3
    ours = lambda f: detect_markers(f).centres          # noqa: E731
    sbd = blob_detector()

    def full(f):
        det = detect_markers(f)
        identify(det.centres, I, f)

    rows = [("detect (ours)", ours),
            ("detect (numpy reference)", lambda f: detect_markers(f, native=False).centres),
            ("detect+identify (ours)", None),
            ("SimpleBlobDetector default", sbd), ("contours+moments", contours_moments)]
    print(f"bench_detect: {len(frames)} frames 640x480 (5 distances x {len(groups)} groups), "
          f"{repeats} timing rounds, OpenCV threads {cv2.getNumThreads()}, native kernel "
          f"{'on' if gn_native.kernel() is not None else 'OFF (numpy fallback)'}")
    print(f"  renderer: {render_ms:8.2f} ms/frame (first render includes the ray-map cache)")
    t_render = timed(lambda _: render(target, I, pose_from_axis(*thesis_data.POSES[2.0][0][1:]),
                                      blur_sigma=0.7, noise_sigma=2.0, rng=0), frames[:3], 1)[0]
    print(f"  renderer (cached rays): {t_render:8.2f} ms/frame")
    print(f"  {'method':28s} {'wall ms':>8s} {'cpu best':>9s} {'median':>7s} {'max':>7s} "
          f"{'rms px':>8s} {'found':>6s}")
    times = {}
    for name, fn in rows:
        t, cpu, med, mx = timed(full if fn is None else fn, frames, repeats)
        times[name] = med
        if fn is None:
            print(f"  {name:28s} {t:8.3f} {cpu:9.3f} {med:7.3f} {mx:7.3f}")
            continue
        accs = [accuracy(fn(f), tr) for f, tr in zip(frames, truths)]
        rms = np.sqrt(np.nanmean([x[0] ** 2 for x in accs]))
        found = np.mean([x[1] for x in accs])
        times[name + " rms"] = rms
        print(f"  {name:28s} {t:8.3f} {cpu:9.3f} {med:7.3f} {mx:7.3f} {rms:8.4f} {found:6.1%}")
    st, ncand = stages(frames, repeats)
    print(f"  where the time goes (CPU ms per frame, each stage alone, median; "
          f"{ncand:.1f} candidate blobs per frame):")
    for name, v in st.items():
        print(f"    {name:30s} {v:7.3f}")
    print(f"    {'sum of the stages':30s} {sum(st.values()):7.3f}")
    ours_t, base = times["detect (ours)"], times["contours+moments"]
    rms = times["detect (ours) rms"]
    print(f"  ratio (CPU) detect / contours+moments: {ours_t / base:.2f}x; detect / "
          f"SimpleBlobDetector: {ours_t / times['SimpleBlobDetector default']:.2f}x; numpy "
          f"reference / detect: {times['detect (numpy reference)'] / ours_t:.2f}x")
    goals = [
        (f"detect {ours_t:.2f} ms/frame (CPU, median of {repeats} rounds) < 3 ms; baseline "
         f"contours+moments {base:.2f} ms", ours_t < 3.0),
        (f"accuracy {rms:.4f} px RMS <= 0.025 (contours+moments "
         f"{times['contours+moments rms']:.4f} px)", rms <= 0.025),
    ]
    print("  goals:")
    for text, ok in goals:
        print(f"    [{'PASS' if ok else 'FAIL'}] {text}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
