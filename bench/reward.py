"""Benchmark: images/s of the whole VLM reward path against bare encode_image and a naive path.

whole = uint8 frames (n_envs x views) -> torch preprocessing -> encode_image -> projection score
        -> mean over views -> shaping, i.e. ``VLMRewardModel.score`` + ``RewardShaper``;
bare  = ``model.encode_image`` on an already preprocessed batch of the same size (the floor);
naive = open_clip's PIL transform and ``encode_image`` one image at a time, as VLM-RM-style code
        does.

All three run in one process on the same frames, interleaved. Prints images/s and the ratios
whole/bare (target >= 0.9: the wrapper adds under 10%) and whole/naive.

    python bench/reward.py [--model PE-Core-T-16-384] [--envs 16 --views 4] [--repeats 2]
    python bench/reward.py --model PE-Core-bigG-14-448 --device cuda --precision bf16 --envs 16 --views 6
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import torch

import rmtl  # noqa: F401
from rmtl.config.schema import ShapingConfig
from rmtl.rewards.shaping import RewardShaper
from rmtl.vlm.embedder import OpenClipEmbedder, preprocess_frames
from rmtl.vlm.reward_model import VLMRewardModel

PROMPTS = [
    "a two-finger robot gripper with open jaws centered above a red cube",
    "a robot gripper pinching a red cube between two fingers",
    "a robot gripper lifting a red cube between its fingers",
]


def sync(device):
    if device.type == "cuda":
        torch.cuda.synchronize()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--model", default="PE-Core-T-16-384")
    ap.add_argument("--pretrained", default=None, help="weights (default: random)")
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--precision", default="auto")
    ap.add_argument("--image-size", type=int, default=None, help="override the model input size")
    ap.add_argument(
        "--frame-size", type=int, default=None, help="render size (default: model input)"
    )
    ap.add_argument("--envs", type=int, default=16)
    ap.add_argument("--views", type=int, default=4)
    ap.add_argument("--batch", type=int, default=64, help="VLM batch size")
    ap.add_argument("--repeats", type=int, default=2)
    ap.add_argument("--naive-images", type=int, default=16, help="images for the naive path")
    ap.add_argument(
        "--flops-per-image", type=float, default=None, help="for the FLOP-bound fraction"
    )
    ap.add_argument("--peak-tflops", type=float, default=None, help="device peak, for the fraction")
    args = ap.parse_args()

    emb = OpenClipEmbedder(
        args.model, args.pretrained, args.device, args.precision, args.image_size
    )
    dev = emb.device
    S = args.frame_size or emb.input_size
    n_img = args.envs * args.views
    rng = np.random.default_rng(0)
    frames = rng.integers(0, 255, size=(args.envs, args.views, S, S, 3), dtype=np.uint8)
    rm = VLMRewardModel(emb, PROMPTS, "a robot gripper and a red cube on a table", 0.9, args.batch)
    shaper = RewardShaper(ShapingConfig(), args.envs, 3)
    phases = rng.integers(0, 3, size=args.envs)
    pre = preprocess_frames(
        torch.from_numpy(frames.reshape(n_img, S, S, 3)).to(dev), emb.preprocess
    )

    def whole():
        per_view = rm.score(frames, phases)
        raw = per_view.mean(axis=1)
        for i in range(args.envs):
            shaper.step(i, float(raw[i]))

    @torch.no_grad()
    def bare():
        with emb._autocast():
            for i in range(0, n_img, args.batch):
                emb.model.encode_image(pre[i : i + args.batch])

    import open_clip
    from PIL import Image

    tf = open_clip.image_transform(
        emb.preprocess.size,
        is_train=False,
        mean=emb.preprocess.mean,
        std=emb.preprocess.std,
        resize_mode=emb.preprocess.resize_mode,
        interpolation=emb.preprocess.interpolation,
    )
    flat = frames.reshape(n_img, S, S, 3)

    @torch.no_grad()
    def naive():
        for k in range(args.naive_images):
            x = tf(Image.fromarray(flat[k])).unsqueeze(0).to(dev)
            with emb._autocast():
                e = emb.model.encode_image(x)
            e = torch.nn.functional.normalize(e.float(), dim=-1)
            rm.scorer(e, torch.tensor([int(phases[k % args.envs])], device=dev))

    whole()
    bare()
    naive()  # warm-up
    times = {"whole": 0.0, "bare": 0.0, "naive": 0.0}
    for _ in range(args.repeats):
        for name, fn in (("whole", whole), ("bare", bare), ("naive", naive)):
            sync(dev)
            t0 = time.perf_counter()
            fn()
            sync(dev)
            times[name] += time.perf_counter() - t0
    ips = {
        "whole": n_img * args.repeats / times["whole"],
        "bare": n_img * args.repeats / times["bare"],
        "naive": args.naive_images * args.repeats / times["naive"],
    }
    print(
        f"model {args.model} (input {emb.input_size}, frames {S}px), device {dev}, "
        f"precision {args.precision}, batch {args.batch}, {args.envs} envs x {args.views} views"
    )
    for k, v in ips.items():
        print(f"{k:>6}: {v:9.1f} images/s")
    print(f"ratio whole/bare  = {ips['whole'] / ips['bare']:.3f}  (target >= 0.9)")
    print(f"ratio whole/naive = {ips['whole'] / ips['naive']:.2f}x")
    if args.flops_per_image and args.peak_tflops:
        frac = ips["whole"] * args.flops_per_image / (args.peak_tflops * 1e12)
        print(f"FLOP-bound fraction (whole) = {frac:.3f}")


if __name__ == "__main__":
    main()
