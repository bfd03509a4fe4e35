"""Render speed of the synthetic benchmark renderer: frames/s for V views at W x H.

    python scripts/bench_render.py [--views 4] [--size 640x480] [--frames 10] [--threads 2]
        [--device cpu] [--dtype float32]

Prints name=value lines: setup_s (rays and the static room, once per rig), frame_s (median
wall seconds per frame: the person, its shadow, camera effects), fps, frame_cpu_s (CPU seconds
of all threads per frame; on a loaded machine wall time overstates the cost), and the frame
rate with the per-frame plate as well.
"""
from __future__ import annotations

import argparse
import statistics
import time

import torch

from torchtrack.experiments.mocap import load_motion
from torchtrack.experiments.synthetic import SceneRenderer, body_primitives, default_rig, place_motion
from torchtrack.synth import parse_size


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--views", type=int, default=4)
    p.add_argument("--size", type=parse_size, default=(640, 480))
    p.add_argument("--frames", type=int, default=10)
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--device", default="cpu")
    p.add_argument("--dtype", choices=("float32", "float64"), default="float32")
    args = p.parse_args(argv)
    torch.set_num_threads(args.threads)
    device, dtype = torch.device(args.device), getattr(torch, args.dtype)

    def sync() -> None:
        if device.type == "cuda":
            torch.cuda.synchronize(device)

    motion = place_motion(load_motion("builtin:walk", frames=args.frames + 2))
    body = body_primitives(motion).to(device=device, dtype=dtype)
    t0 = time.perf_counter()
    renderer = SceneRenderer(default_rig(args.views, args.size, dtype=dtype, device=device))
    sync()
    setup = time.perf_counter() - t0
    renderer.render(body.frame(0), 0)  # warm-up
    times, with_plate, cpu = [], [], []
    for t in range(1, args.frames + 1):
        sync()
        t0, c0 = time.perf_counter(), time.process_time()
        renderer.render(body.frame(t), t)
        sync()
        times.append(time.perf_counter() - t0)
        cpu.append(time.process_time() - c0)
    for t in range(1, min(args.frames, 5) + 1):
        t0 = time.perf_counter()
        renderer.render(body.frame(t), t, plate=True)
        sync()
        with_plate.append(time.perf_counter() - t0)
    frame_s = statistics.median(times)
    plate_s = statistics.median(with_plate)
    print(f"device={device}")
    print(f"dtype={args.dtype}")
    print(f"threads={torch.get_num_threads()}")
    print(f"views={args.views}")
    print(f"size={args.size[0]}x{args.size[1]}")
    print(f"setup_s={setup:.3f}")
    print(f"frame_s={frame_s:.4f}")
    print(f"fps={1.0 / frame_s:.3f}")
    # CPU seconds of all threads per frame: on a shared machine wall time overstates the cost
    print(f"frame_cpu_s={statistics.median(cpu):.4f}")
    print(f"frame_with_plate_s={plate_s:.4f}")
    print(f"fps_with_plate={1.0 / plate_s:.3f}")


if __name__ == "__main__":
    main()
