"""Train the small semantic segmenter the demo uses on synthetic renders; export it to ONNX.

The model is an ordinary semantic-segmentation export (input RGB 0-1 [1, 3, 188, 621],
logits [1, 6, 94, 311]: half resolution, the adapter upsamples) so it runs through the same
adapter as any user's model. It is a small encoder-decoder CNN (strides 2-4-8, dilated
context at 1/8 for a receptive field wider than a near car, skips at 1/4 and 1/2, the image
row as an extra input channel: an object's size in pixels depends on its row). Actor colours
are random, so the class can only come from shape and context, which a per-pixel model could
not see. Trained with PyTorch on seeds the demo and the tests do not use, scored per pixel
on held-out seeds.

Training needs PyTorch, which the runtime does not (inference is onnxruntime):
    .venv/bin/pip install -r requirements-train.txt
    .venv/bin/python scripts/train_synthetic_segmenter.py [--out latte_ros/models/synthetic_segmenter.onnx]
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np
import onnxruntime as ort
import torch
from torch import nn

from latte_ros.datasets.synthetic import CLASS_IDS, Synthetic, SyntheticConfig

CLASSES = ("background", "Car", "Van", "Truck", "Pedestrian", "Cyclist")
HEIGHT, WIDTH = 188, 621
TRAIN_SEEDS, TEST_SEEDS = tuple(range(101, 221)), tuple(range(300, 305))  # many seeds: many actor colours
RENDERS_PER_SEED = 4
CROP_WIDTH = 320


def block(c_in: int, c_out: int, stride: int = 1, dilation: int = 1) -> nn.Sequential:
    return nn.Sequential(nn.Conv2d(c_in, c_out, 3, stride, padding=dilation, dilation=dilation, bias=False),
                         nn.BatchNorm2d(c_out), nn.ReLU(inplace=True))


class Segmenter(nn.Module):
    def __init__(self, classes: int = len(CLASSES)) -> None:
        super().__init__()
        rows = (torch.arange(HEIGHT, dtype=torch.float32) / HEIGHT - 0.5).view(1, 1, HEIGHT, 1)
        self.register_buffer("rows", rows)
        self.down2 = nn.Sequential(block(4, 16, 2), block(16, 16))
        self.down4 = nn.Sequential(block(16, 32, 2), block(32, 32))
        self.down8 = nn.Sequential(block(32, 48, 2), block(48, 48, dilation=2), block(48, 48, dilation=4),
                                   block(48, 48, dilation=8))
        self.up4 = block(48 + 32, 32)
        self.up2 = block(32 + 16, 24)
        self.head = nn.Conv2d(24, classes, 1)

    def forward(self, image: torch.Tensor) -> torch.Tensor:
        rows = self.rows.expand(image.shape[0], 1, image.shape[2], image.shape[3])
        x2 = self.down2(torch.cat([image, rows], dim=1))
        x4 = self.down4(x2)
        x8 = self.down8(x4)
        u4 = self.up4(torch.cat([nn.functional.interpolate(x8, size=x4.shape[2:], mode="bilinear",
                                                           align_corners=False), x4], dim=1))
        u2 = self.up2(torch.cat([nn.functional.interpolate(u4, size=x2.shape[2:], mode="bilinear",
                                                           align_corners=False), x2], dim=1))
        return self.head(u2)


def renders(seeds: tuple[int, ...], per_seed: int) -> tuple[np.ndarray, np.ndarray]:
    """(images uint8 [N, H, W, 3], targets int64 [N, H, W] as CLASSES indices)."""
    lookup = np.zeros(max(CLASS_IDS.values()) + 1, dtype=np.int64)
    for index, name in enumerate(CLASSES[1:], start=1):
        lookup[CLASS_IDS[name]] = index
    images, targets = [], []
    frames = 20
    for seed in seeds:
        dataset = Synthetic(SyntheticConfig(frames=frames, seed=seed))
        for k in np.linspace(0, frames - 1, per_seed).astype(int):
            frame = dataset[int(k)]
            images.append(frame.image)
            targets.append(lookup[frame.extra["image_class"]])
    return np.stack(images), np.stack(targets)


def half_resolution(targets: np.ndarray) -> np.ndarray:
    """Targets at the logits' resolution (every other pixel; odd sizes round up)."""
    return targets[:, ::2, ::2]


def train(images: np.ndarray, targets: np.ndarray, epochs: int, seed: int = 0) -> Segmenter:
    torch.manual_seed(seed)
    model = Segmenter()
    x = torch.from_numpy(images).permute(0, 3, 1, 2).float() / 255.0
    y = torch.from_numpy(half_resolution(targets))
    counts = torch.bincount(y.flatten(), minlength=len(CLASSES)).float()
    # rare classes (cyclists, trucks) weigh more, but not by the full ratio: that over-paints them
    weight = (counts.sum() / counts.clamp(min=1)).sqrt()
    loss_fn = nn.CrossEntropyLoss(weight=weight / weight.mean())
    optimiser = torch.optim.AdamW(model.parameters(), lr=4e-3, weight_decay=1e-4)
    batch = 8
    steps = epochs * (-(-len(x) // batch))
    schedule = torch.optim.lr_scheduler.OneCycleLR(optimiser, max_lr=4e-3, total_steps=steps)
    generator = torch.Generator().manual_seed(seed)
    for epoch in range(epochs):
        model.train()
        order, total, start = torch.randperm(len(x), generator=generator), 0.0, time.perf_counter()
        for first in range(0, len(x), batch):
            index = order[first:first + batch]
            # a random 320 px wide window: half the cost per step, and the row is what matters
            left = 2 * int(torch.randint(0, (WIDTH - CROP_WIDTH) // 2, (1,), generator=generator))
            images_batch = x[index, :, :, left:left + CROP_WIDTH]
            targets_batch = y[index, :, left // 2:(left + CROP_WIDTH) // 2]
            if torch.rand(1, generator=generator).item() < 0.5:  # mirror: the street is symmetric
                images_batch, targets_batch = images_batch.flip(-1), targets_batch.flip(-1)
            loss = loss_fn(model(images_batch), targets_batch)
            optimiser.zero_grad()
            loss.backward()
            optimiser.step()
            schedule.step()
            total += loss.item() * len(index)
        print(f"epoch {epoch + 1}/{epochs}: loss {total / len(x):.4f} ({time.perf_counter() - start:.0f} s)",
              flush=True)
    return model.eval()


def export(model: Segmenter, path: Path) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    torch.onnx.export(model, (torch.zeros(1, 3, HEIGHT, WIDTH),), str(path), input_names=["image"],
                      output_names=["logits"], opset_version=17, dynamo=False)
    path.with_suffix(".labels").write_text("\n".join(CLASSES) + "\n")


def score(path: Path, images: np.ndarray, targets: np.ndarray) -> None:
    """Per-pixel precision and recall of the exported graph, as onnxruntime runs it."""
    session = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    confusion = np.zeros((len(CLASSES), len(CLASSES)), dtype=np.int64)
    for image, target in zip(images, half_resolution(targets)):
        logits = session.run(None, {"image": (image.transpose(2, 0, 1)[None] / 255.0).astype(np.float32)})[0][0]
        np.add.at(confusion, (target.ravel(), logits.argmax(0).ravel()), 1)
    recall = confusion.diagonal() / np.maximum(confusion.sum(1), 1)
    precision = confusion.diagonal() / np.maximum(confusion.sum(0), 1)
    print(f"held-out seeds {TEST_SEEDS}, {len(images)} renders, per pixel:")
    for c, name in enumerate(CLASSES):
        print(f"  {name:<11} precision {precision[c]:.3f} recall {recall[c]:.3f}")


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default=str(Path(__file__).resolve().parents[1] / "latte_ros" / "models"
                                             / "synthetic_segmenter.onnx"))
    parser.add_argument("--epochs", type=int, default=80)
    parser.add_argument("--cache", default="", help="an .npz to keep the rendered training set in")
    options = parser.parse_args()
    torch.set_num_threads(max(1, torch.get_num_threads()))
    cache = Path(options.cache) if options.cache else None
    if cache and cache.exists():
        data = np.load(cache)
        images, targets = data["images"], data["targets"]
    else:
        images, targets = renders(TRAIN_SEEDS, RENDERS_PER_SEED)
        if cache:
            np.savez(cache, images=images, targets=targets)
    print(f"{len(images)} training renders", flush=True)
    model = train(images, targets, options.epochs)
    out = Path(options.out)
    export(model, out)
    score(out, *renders(TEST_SEEDS, RENDERS_PER_SEED))
    print(f"wrote {out} ({out.stat().st_size / 1024:.0f} KiB)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
