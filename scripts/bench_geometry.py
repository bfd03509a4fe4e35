"""How deep the true poses of the benchmark motions interpenetrate under the framework's geometry test.

    python scripts/bench_geometry.py [MOTION ...] [--rate 30] [--count 30]

For each benchmark motion (``torchtrack.experiments.benchmark``; default all) the window at
--rate Hz is placed, the body shape and oracle poses fitted as ``torchtrack.synth`` does (no
rendering), and the framework's test (``self_intersecting``) and the penetration depths
(``penetration_depth``, mm: left forearm-torso, right forearm-torso, calves) printed.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def main(argv=None) -> int:
    import torch

    from torchtrack.body import BodyModel
    from torchtrack.body.fit import fit_body_shape, fit_pose
    from torchtrack.body.geometry import penetration_depth, self_intersecting
    from torchtrack.experiments.mocap import load_motion
    from torchtrack.experiments.synthetic import body_primitives
    from torchtrack.experiments.synthetic.pipeline import cone_radii, place_motion
    from torchtrack.experiments import benchmark as bm

    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("motions", nargs="*")
    p.add_argument("--rate", type=float, default=30.0)
    p.add_argument("--count", type=int, default=30)
    args = p.parse_args(argv)
    torch.set_num_threads(1)
    for name in args.motions or list(bm.MOTIONS):
        entry = bm.MOTIONS[name]
        if not entry.path().exists():
            print(f"{name}: skipped, {entry.path()} not found")
            continue
        m = load_motion(entry.path())
        m = m.resample(args.rate) if abs(m.fps - args.rate) > 1e-6 else m
        first = int(round(entry.start_s * args.rate))
        placed = place_motion(m[first:first + args.count])
        shape = fit_body_shape(placed, radii=cone_radii(body_primitives(placed)))
        fit = fit_pose(shape, placed.joints, return_residual=True)
        model = BodyModel(shape)
        state = model(fit.poses.to(model.dtype))
        depth, failing = penetration_depth(state), self_intersecting(state)
        print(f"{name:16s} ({entry.split}) test fails {int(failing.sum()):2d}/{len(failing)}; deepest mm "
              f"(l forearm-torso, r forearm-torso, calves) {[round(x, 1) for x in depth.amax(0).tolist()]}; "
              f"frames > 0 {[int(x) for x in (depth > 0).sum(0).tolist()]}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
