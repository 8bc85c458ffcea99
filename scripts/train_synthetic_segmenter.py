"""Train the small semantic segmenter the demo uses on synthetic renders; export it to ONNX.

The model is an ordinary semantic-segmentation export (input RGB 0-1 [1, 3, 188, 621],
logits [1, 6, 188, 621]) so it runs through the same adapter as any user's model. Fixed
multi-scale features (colour, local means and contrast at 5 px, at 28/60 px on a 1/4 grid
and at 112 px on a 1/16 grid, the image row) feed a 3-layer per-pixel MLP (1x1 convolutions). The features are an
ONNX graph run by onnxruntime, so training sees exactly what inference computes; the MLP is
trained with numpy (Adam, class-balanced pixel batches) on seeds the demo and the tests do
not use, and scored on a held-out seed.

Run: .venv/bin/python scripts/train_synthetic_segmenter.py [--out latte_ros/models/synthetic_segmenter.onnx]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
import onnx
import onnxruntime as ort
from onnx import TensorProto, helper, numpy_helper

from latte_ros.datasets.synthetic import CLASS_IDS, Synthetic, SyntheticConfig

CLASSES = ("background", "Car", "Van", "Truck", "Pedestrian", "Cyclist")
HEIGHT, WIDTH = 188, 621
TRAIN_SEEDS, TEST_SEED = tuple(range(101, 181)), 200  # many seeds: many actor colours
HIDDEN = 64


def _const(name: str, array: np.ndarray) -> onnx.TensorProto:
    return numpy_helper.from_array(np.asarray(array, dtype=np.float32), name)


def _box_kernel(size: int, channels: int = 3) -> np.ndarray:
    return np.full((channels, 1, size, size), 1.0 / (size * size), dtype=np.float32)


def feature_nodes() -> tuple[list, list, int]:
    """(nodes, initializers, feature count) computing the features from input ``image``."""
    inits = [_const("k5", _box_kernel(5)), _const("k7", _box_kernel(7)), _const("k15", _box_kernel(15)),
             _const("rows", (np.arange(HEIGHT, dtype=np.float32) / HEIGHT - 0.5).reshape(1, 1, HEIGHT, 1)),
             _const("zero_col", np.zeros((1, 1, 1, WIDTH))), _const("scales", [1.0, 1.0, 4.0, 4.0])]

    def dw(name, src, kernel, pad):
        return helper.make_node("Conv", [src, kernel], [name], group=3, pads=[pad] * 4)

    nodes = [
        dw("m5", "image", "k5", 2),
        helper.make_node("Sub", ["image", "m5"], ["d5s"]), helper.make_node("Abs", ["d5s"], ["d5"]),
        helper.make_node("AveragePool", ["image"], ["small"], kernel_shape=[4, 4], strides=[4, 4], ceil_mode=1),
        dw("c7", "small", "k7", 3), dw("c15", "small", "k15", 7),
        helper.make_node("Sub", ["small", "c7"], ["t7s"]), helper.make_node("Abs", ["t7s"], ["t7a"]),
        dw("t7", "t7a", "k7", 3),
        helper.make_node("AveragePool", ["small"], ["tiny"], kernel_shape=[4, 4], strides=[4, 4], ceil_mode=1),
        dw("g7", "tiny", "k7", 3),
        helper.make_node("Resize", ["g7", "", "scales"], ["g7_up"], mode="linear"),
        helper.make_node("Slice", ["g7_up", "starts_small", "ends_small", "axes"], ["g7_small"]),
        helper.make_node("Concat", ["c7", "c15", "t7", "g7_small"], ["coarse"], axis=1),
        helper.make_node("Resize", ["coarse", "", "scales"], ["coarse_up_raw"], mode="linear"),
        helper.make_node("Slice", ["coarse_up_raw", "starts", "ends", "axes"], ["coarse_up"]),
        helper.make_node("Add", ["rows", "zero_col"], ["ypos"]),
        helper.make_node("Concat", ["image", "m5", "d5", "coarse_up", "ypos"], ["features"], axis=1),
    ]
    inits += [numpy_helper.from_array(np.array([0, 0], dtype=np.int64), "starts"),
              numpy_helper.from_array(np.array([HEIGHT, WIDTH], dtype=np.int64), "ends"),
              numpy_helper.from_array(np.array([2, 3], dtype=np.int64), "axes"),
              numpy_helper.from_array(np.array([0, 0], dtype=np.int64), "starts_small"),
              numpy_helper.from_array(np.array([-(-HEIGHT // 4), -(-WIDTH // 4)], dtype=np.int64), "ends_small")]
    return nodes, inits, 3 + 3 + 3 + 12 + 1


def _graph(nodes, inits, outputs) -> onnx.ModelProto:
    image = helper.make_tensor_value_info("image", TensorProto.FLOAT, [1, 3, HEIGHT, WIDTH])
    graph = helper.make_graph(nodes, "synthetic_segmenter", [image], outputs, inits)
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 17)], producer_name="latte_ros")
    model.ir_version = 8
    onnx.checker.check_model(model)
    return model


def features_of(images: list[np.ndarray]) -> list[np.ndarray]:
    nodes, inits, count = feature_nodes()
    out = helper.make_tensor_value_info("features", TensorProto.FLOAT, [1, count, HEIGHT, WIDTH])
    session = ort.InferenceSession(_graph(nodes, inits, [out]).SerializeToString(), providers=["CPUExecutionProvider"])
    return [session.run(None, {"image": (im.transpose(2, 0, 1)[None] / 255.0).astype(np.float32)})[0][0]
            for im in images]


def renders(seed: int, frames: int) -> tuple[list[np.ndarray], list[np.ndarray]]:
    dataset = Synthetic(SyntheticConfig(frames=frames, seed=seed))
    lookup = np.zeros(max(CLASS_IDS.values()) + 1, dtype=np.int64)
    for index, name in enumerate(CLASSES[1:], start=1):
        lookup[CLASS_IDS[name]] = index
    images, targets = [], []
    for k in range(0, frames, max(1, frames // 2)):
        frame = dataset[k]
        images.append(frame.image)
        targets.append(lookup[frame.extra["image_class"]])
    return images, targets


def train_mlp(x: np.ndarray, y: np.ndarray, epochs: int = 40, batch: int = 4096, lr: float = 3e-3,
              seed: int = 0) -> list[np.ndarray]:
    rng = np.random.default_rng(seed)
    sizes = [x.shape[1], HIDDEN, HIDDEN, len(CLASSES)]
    weights = []
    for a, b in zip(sizes[:-1], sizes[1:]):
        weights += [rng.normal(0, np.sqrt(2.0 / a), (a, b)).astype(np.float32), np.zeros(b, np.float32)]
    moments = [np.zeros_like(w) for w in weights]
    velocities = [np.zeros_like(w) for w in weights]
    step = 0
    for epoch in range(epochs):
        order = rng.permutation(len(x))
        for start in range(0, len(x), batch):
            index = order[start:start + batch]
            grads, _ = _forward_backward(weights, x[index], y[index])
            step += 1
            for k, g in enumerate(grads):  # Adam
                moments[k] = 0.9 * moments[k] + 0.1 * g
                velocities[k] = 0.999 * velocities[k] + 0.001 * g * g
                m_hat, v_hat = moments[k] / (1 - 0.9 ** step), velocities[k] / (1 - 0.999 ** step)
                weights[k] -= lr * m_hat / (np.sqrt(v_hat) + 1e-8)
        if epoch % 10 == 9:
            _, loss = _forward_backward(weights, x[:50000], y[:50000])
            print(f"epoch {epoch + 1}: loss {loss:.4f}", flush=True)
    return weights


def _forward_backward(weights, x, y):
    w1, b1, w2, b2, w3, b3 = weights
    h1 = np.maximum(x @ w1 + b1, 0)
    h2 = np.maximum(h1 @ w2 + b2, 0)
    logits = h2 @ w3 + b3
    logits -= logits.max(axis=1, keepdims=True)
    p = np.exp(logits)
    p /= p.sum(axis=1, keepdims=True)
    loss = float(-np.mean(np.log(p[np.arange(len(y)), y] + 1e-9)))
    d = p
    d[np.arange(len(y)), y] -= 1
    d /= len(y)
    g3, gb3 = h2.T @ d, d.sum(0)
    d2 = (d @ w3.T) * (h2 > 0)
    g2, gb2 = h1.T @ d2, d2.sum(0)
    d1 = (d2 @ w2.T) * (h1 > 0)
    g1, gb1 = x.T @ d1, d1.sum(0)
    return [g1, gb1, g2, gb2, g3, gb3], loss


def export(weights: list[np.ndarray], mean: np.ndarray, std: np.ndarray, path: Path) -> None:
    nodes, inits, count = feature_nodes()
    w1, b1, w2, b2, w3, b3 = weights
    # standardisation folded into the first layer: (f - mean) / std . w1 = f . (w1 / std) - mean / std . w1
    w1_folded = w1 / std[:, None]
    b1_folded = b1 - (mean / std) @ w1
    layers = [(w1_folded, b1_folded), (w2, b2), (w3, b3)]
    src = "features"
    for k, (w, b) in enumerate(layers):
        inits += [_const(f"w{k}", w.T.reshape(w.shape[1], w.shape[0], 1, 1)), _const(f"b{k}", b)]
        nodes.append(helper.make_node("Conv", [src, f"w{k}", f"b{k}"], [f"z{k}" if k < 2 else "logits"]))
        if k < 2:
            nodes.append(helper.make_node("Relu", [f"z{k}"], [f"h{k}"]))
            src = f"h{k}"
    out = helper.make_tensor_value_info("logits", TensorProto.FLOAT, [1, len(CLASSES), HEIGHT, WIDTH])
    model = _graph(nodes, inits, [out])
    path.parent.mkdir(parents=True, exist_ok=True)
    onnx.save(model, str(path))
    path.with_suffix(".labels").write_text("\n".join(CLASSES) + "\n")


def sample(features: list[np.ndarray], targets: list[np.ndarray], per_class: int, rng) -> tuple[np.ndarray, np.ndarray]:
    xs, ys = [], []
    flat_x = np.concatenate([f.reshape(f.shape[0], -1).T for f in features])
    flat_y = np.concatenate([t.ravel() for t in targets])
    for c in range(len(CLASSES)):
        index = np.flatnonzero(flat_y == c)
        if len(index):
            pick = rng.choice(index, size=min(per_class, len(index)) if c else per_class * 2, replace=len(index) < per_class)
            xs.append(flat_x[pick])
            ys.append(flat_y[pick])
    return np.concatenate(xs), np.concatenate(ys)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default=str(Path(__file__).resolve().parents[1] / "latte_ros" / "models"
                                             / "synthetic_segmenter.onnx"))
    parser.add_argument("--epochs", type=int, default=40)
    options = parser.parse_args()
    rng = np.random.default_rng(0)
    images, targets = [], []
    for seed in TRAIN_SEEDS:
        im, tg = renders(seed, 20)
        images += im
        targets += tg
    print(f"{len(images)} training renders", flush=True)
    x, y = sample(features_of(images), targets, 40000, rng)
    mean, std = x.mean(axis=0), x.std(axis=0) + 1e-6
    weights = train_mlp((x - mean) / std, y, epochs=options.epochs)
    export(weights, mean, std, Path(options.out))
    test_images, test_targets = [], []
    for seed in (TEST_SEED, TEST_SEED + 1, TEST_SEED + 2):
        im, tg = renders(seed, 20)
        test_images += im
        test_targets += tg
    session = ort.InferenceSession(options.out, providers=["CPUExecutionProvider"])
    confusion = np.zeros((len(CLASSES), len(CLASSES)), dtype=np.int64)
    for image, target in zip(test_images, test_targets):
        logits = session.run(None, {"image": (image.transpose(2, 0, 1)[None] / 255.0).astype(np.float32)})[0][0]
        np.add.at(confusion, (target.ravel(), logits.argmax(0).ravel()), 1)
    recall = confusion.diagonal() / np.maximum(confusion.sum(1), 1)
    precision = confusion.diagonal() / np.maximum(confusion.sum(0), 1)
    print(f"held-out seed {TEST_SEED}, {len(test_images)} renders, per-pixel:")
    for c, name in enumerate(CLASSES):
        print(f"  {name:<11} precision {precision[c]:.3f} recall {recall[c]:.3f}")
    print(f"wrote {options.out} ({Path(options.out).stat().st_size / 1024:.0f} KiB)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
