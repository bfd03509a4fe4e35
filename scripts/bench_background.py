"""The background models side by side: time per frame and agreement with the true masks.

    python scripts/bench_background.py [--data SEQ] [--frames 10] [--threads 1]

On a rendered sequence with empty-scene plates and true masks (default: the 4-view 640x480 walk
of ``scripts/bench_tracking.py``, rendered once into its cache), every model learns the plates
and classifies the frames:

- ``mixture``: the exact Gaussian-mixture model (``observe.background_model=mixture``, the
  default), its per-pixel test by the C++ operator, and by the torch reference;
- ``median``: the plates' per-pixel median and noise level (``observe.background_model=median``),
  the same two ways;
- ``opencv-mog2``: OpenCV's ``BackgroundSubtractorMOG2`` learning the same plates (learning rate
  0 on the frames), for reference, where OpenCV is installed (the ``dev`` extra).

Printed per model: the per-pixel test alone and the whole foreground (test and clean-up) in
process CPU milliseconds a frame (4 views), and the IoU of the cleaned foreground (> 0.75) with the
true masks, per view, over the frames. One Markdown table.
"""
from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

import torch

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def cpu_ms(fn, frames) -> float:
    """Median process CPU ms of ``fn(frame)`` over ``frames`` (after one warm-up call)."""
    fn(frames[0])
    times = []
    for f in frames:
        c0 = time.process_time()
        fn(f)
        times.append(1e3 * (time.process_time() - c0))
    return statistics.median(times)


def iou(masks, truths) -> list[float]:
    inter = union = 0
    for m, t in zip(masks, truths):
        inter = inter + (m & t).flatten(1).sum(1)
        union = union + (m | t).flatten(1).sum(1)
    return [float(v) for v in inter / union.clamp_min(1)]


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--data", type=Path, default=None, help="a sequence with plates and true masks")
    p.add_argument("--frames", type=int, default=10, help="frames classified (evenly spaced)")
    p.add_argument("--threads", type=int, default=1)
    args = p.parse_args(argv)
    torch.set_num_threads(args.threads)

    from dataclasses import replace

    from torchtrack.data import load_sequence
    from torchtrack.observe import BackgroundModel, ObserveSettings
    from torchtrack.observe.background import classify_foreground
    from torchtrack.observe.plate import RecordingBackground

    if args.data is None:
        sys.path.insert(0, str(ROOT / "scripts"))
        from bench_tracking import bench_sequence
        args.data = bench_sequence(Path("~/.cache/torchtrack/bench"), 4, (640, 480))
    seq = load_sequence(args.data.expanduser())
    if seq.background is None or seq.ground_truth_masks(0) is None:
        raise SystemExit(f"{args.data}: expected a sequence with empty-scene plates and true masks")
    picks = sorted({round(i * (len(seq) - 1) / max(args.frames - 1, 1)) for i in range(args.frames)})
    images = [seq[t].images.float() for t in picks]
    truths = [seq.ground_truth_masks(t) > 0.5 for t in picks]
    plates = torch.stack([seq.background[t].images.float() for t in range(len(seq.background))])
    oc = ObserveSettings()
    rows = []

    mixture = BackgroundModel.from_settings(oc).fit(plates)
    comp = mixture._components()
    for native_ok, label in ((True, "mixture (C++ test)"), (False, "mixture (torch test)")):
        test = lambda x, n=native_ok: classify_foreground(mixture.state, x, mixture.params, with_shadows=True,  # noqa: E731
                                                          components=comp, native_ok=n)
        whole = lambda x, n=native_ok: mixture.foreground(x, native_ok=n)  # noqa: E731
        rows.append((label, cpu_ms(test, images), cpu_ms(whole, images), iou([whole(x) > 0.75 for x in images], truths)))

    settings = replace(oc.plate, morph_kernel=oc.morph_kernel, close_kernel=oc.close_kernel,
                       fill_holes=oc.fill_holes, keep_largest=oc.keep_largest, shadows=oc.shadows)
    median = RecordingBackground.from_plates(plates, settings)
    for native_ok, label in ((True, "median (C++ test)"), (False, "median (torch test)")):
        test = lambda x, n=native_ok: median.foreground_raw(x, native_ok=n)  # noqa: E731
        whole = lambda x, n=native_ok: median.foreground(x, native_ok=n)  # noqa: E731
        rows.append((label, cpu_ms(test, images), cpu_ms(whole, images), iou([whole(x) > 0.75 for x in images], truths)))

    try:
        import cv2
        import numpy as np
    except ImportError:
        print("# opencv-mog2 skipped: OpenCV is not installed (pip install -e '.[dev]')", file=sys.stderr)
    else:
        cv2.setNumThreads(args.threads)
        subtractors = [cv2.createBackgroundSubtractorMOG2(history=len(plates), detectShadows=True)
                       for _ in range(seq.num_views)]
        as_u8 = lambda x: (x.permute(0, 2, 3, 1) * 255).round().to(torch.uint8).numpy()[..., ::-1]  # noqa: E731
        for plate in plates:
            for sub, view in zip(subtractors, as_u8(plate)):
                sub.apply(np.ascontiguousarray(view), learningRate=-1)

        def mog2(x):
            return torch.from_numpy(np.stack([sub.apply(np.ascontiguousarray(v), learningRate=0) == 255
                                              for sub, v in zip(subtractors, as_u8(x))]))[:, None]
        rows.append(("opencv-mog2 (raw test, shadows removed)", cpu_ms(mog2, images), None,
                     iou([mog2(x) for x in images], truths)))

    print(f"\n{seq.num_views} views {seq.image_size[1]}x{seq.image_size[0]}, {len(plates)} plates, "
          f"{len(images)} frames, {args.threads} thread(s); CPU ms a frame\n")
    print("| model | per-pixel test (ms) | whole foreground (ms) | IoU with the true masks (per view) |")
    print("|---|---|---|---|")
    for label, test_ms, whole_ms, ious in rows:
        whole = "-" if whole_ms is None else f"{whole_ms:.1f}"
        print(f"| {label} | {test_ms:.1f} | {whole} | {', '.join(f'{v:.3f}' for v in ious)} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
