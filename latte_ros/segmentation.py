"""Image models through onnxruntime: one adapter per export layout, one result type.

Formats (``model_format``, or recognised from the model's input/output signature):
- ``yolox``: raw YOLOX head [1, N, 5 + C] (grid offsets on strides 8/16/32, objectness,
  class scores); BGR 0-255, letterboxed top-left with 114.
- ``yolov8``: Ultralytics YOLOv8/YOLO11 detection [1, 4 + C, N] (cx, cy, w, h, class scores);
  ``yolov8-seg`` adds 32 mask coefficients per box and prototypes [1, 32, h, w]. RGB 0-1,
  letterboxed centred with 114.
- ``maskrcnn``: ONNX model zoo Mask R-CNN: image [3, H, W] BGR minus the Caffe means;
  outputs boxes [N, 4], labels [N], scores [N], masks [N, 1, 28, 28].
- ``semantic``: logits [1, C, H, W] for an RGB 0-1 input [1, 3, H, W] (ImageNet-normalised
  when ``normalize`` is set); classes named by the label file.
Detectors can run on overlapping square tiles (``tiles``), merged by class-aware NMS: KITTI's
1242x375 images shrunk to 416 px leave cars a few pixels tall.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from pathlib import Path

import cv2
import numpy as np
import yaml
from scipy.special import expit

from latte_ros.geometry import image_box_area, image_box_intersection
from latte_ros.tile_stitch import Piece, StitchConfig, stitched_groups, union_box

FORMATS = ("yolox", "yolov8", "yolov8-seg", "maskrcnn", "semantic")
CAFFE_MEANS_BGR = np.array([102.9801, 115.9465, 122.7717], dtype=np.float32)
IMAGENET_MEAN = np.array([0.485, 0.456, 0.406], dtype=np.float32)
IMAGENET_STD = np.array([0.229, 0.224, 0.225], dtype=np.float32)
DEFAULT_CLASS_MAP = Path(__file__).with_name("config") / "coco_to_latte.yaml"
SYNTHETIC_MODEL = Path(__file__).with_name("models") / "synthetic_segmenter.onnx"


class ModelError(ValueError):
    """A model that cannot be used: missing, unreadable or of an unknown signature."""


@dataclass
class Detection:
    """One object in image pixels: box (x0, y0, x1, y1), annotation class, score, optional
    full-image boolean mask."""

    box_xyxy: np.ndarray
    cls: str
    score: float
    mask: np.ndarray | None = None
    model_class: str = ""


@dataclass
class ImageLabels:
    """What a model says about an image: detections, and for semantic models a per-pixel
    annotation class index (into ``classes``, -1 for background) with its score and the
    probability that the pixel is any annotated object (a model torn between van and truck
    is still sure it sees a vehicle)."""

    detections: list[Detection] = field(default_factory=list)
    # a detector's boxes scored below its threshold, down to ``weak_score_threshold``: no
    # proposal comes of them, but they tell where it saw something (``fusion.judged_points``)
    weak_detections: list[Detection] = field(default_factory=list)
    class_map: np.ndarray | None = None
    score_map: np.ndarray | None = None
    classes: tuple[str, ...] = ()
    object_map: np.ndarray | None = None


@dataclass(frozen=True)
class SegmentationConfig:
    model_path: str = ""
    model_format: str = "auto"        # one of FORMATS or "auto"
    labels_path: str = ""             # model class names, one per line (default: COCO's 80)
    class_map_path: str = ""          # YAML model class -> annotation class (default: COCO's)
    score_threshold: float = 0.3
    weak_score_threshold: float = 0.1  # ByteTrack's low threshold: weak detections, evidence only
    nms_iou: float = 0.5
    cross_class_iou: float = 0.7      # one object named twice (truck and train): keep the surer
    tiles: int = 0                    # 0: whole image; n: n overlapping square tiles across
    threads: int = 1
    normalize: bool = False           # semantic: ImageNet mean/std


def open_model(path: str, model_format: str = "auto", tiles: int = -1, labels_path: str = "",
               threads: int = 1, score_threshold: float = SegmentationConfig.score_threshold,
               weak_score_threshold: float = SegmentationConfig.weak_score_threshold) -> "ImageModel":
    """An ImageModel from a path ('synthetic': the shipped synthetic-scene segmenter). Tiles
    default to 4 for detectors (wide images) and none for semantic models."""
    model_path = str(SYNTHETIC_MODEL) if path == "synthetic" else path
    config = SegmentationConfig(model_path=model_path, model_format=model_format, labels_path=labels_path,
                                tiles=max(tiles, 0), threads=threads, score_threshold=score_threshold,
                                weak_score_threshold=weak_score_threshold)
    model = ImageModel(config)
    if tiles < 0 and model.format != "semantic":
        model.config = replace(config, tiles=4)
    return model


def load_class_map(path: str | Path = "") -> dict[str, str]:
    """Model class name -> annotation class; names not in the map are ignored."""
    data = yaml.safe_load(Path(path or DEFAULT_CLASS_MAP).read_text())
    if not isinstance(data, dict) or not all(isinstance(v, str) for v in data.values()):
        raise ModelError(f"{path or DEFAULT_CLASS_MAP}: expected a mapping of class names to class names")
    return {str(k): v for k, v in data.items()}


def load_labels(path: str | Path = "") -> list[str]:
    source = Path(path) if path else DEFAULT_CLASS_MAP.with_name("coco_classes.txt")
    return [line.strip() for line in source.read_text().splitlines() if line.strip()]


def recognise_format(input_shapes: list[list], output_shapes: list[list]) -> str:
    """The export layout from the graph's signature (dims may be symbolic strings)."""
    def dims(shape):
        return [d if isinstance(d, int) else -1 for d in shape]

    outs = [dims(s) for s in output_shapes]
    if len(outs) >= 4 and len(outs[3]) == 4 and len(outs[0]) == 2 and outs[0][-1] == 4:
        return "maskrcnn"
    if len(outs) == 2 and len(outs[0]) == 3 and len(outs[1]) == 4:
        return "yolov8-seg"
    if len(outs) == 1 and len(outs[0]) == 3:
        a, b = outs[0][1], outs[0][2]
        # both heads have one row per cell of the stride 8/16/32 grids; where that row count sits
        # tells [1, anchors, 5 + C] (YOLOX) from [1, 4 + C, anchors] (YOLOv8)
        height, width = (dims(input_shapes[0])[-2:] if input_shapes else [-1, -1])
        anchors = sum((height // s) * (width // s) for s in (8, 16, 32)) if height > 0 and width > 0 else -1
        if a == anchors:
            return "yolox"
        if b == anchors:
            return "yolov8"
        return "yolox" if b > 0 and (a < 0 or a > b) else "yolov8"
    if len(outs) == 1 and len(outs[0]) == 4:
        return "semantic"
    raise ModelError(f"unrecognised model signature: inputs {input_shapes}, outputs {output_shapes}")


def letterbox(image: np.ndarray, size: tuple[int, int], centred: bool) -> tuple[np.ndarray, float, tuple[int, int]]:
    """``image`` scaled to fit (w, h) = ``size`` and padded with 114: (padded, scale, (dx, dy))."""
    height, width = image.shape[:2]
    scale = min(size[0] / width, size[1] / height)
    new_w, new_h = max(1, int(round(width * scale))), max(1, int(round(height * scale)))
    resized = cv2.resize(image, (new_w, new_h), interpolation=cv2.INTER_LINEAR)
    padded = np.full((size[1], size[0], 3), 114, dtype=np.uint8)
    dx, dy = ((size[0] - new_w) // 2, (size[1] - new_h) // 2) if centred else (0, 0)
    padded[dy:dy + new_h, dx:dx + new_w] = resized
    return padded, scale, (dx, dy)


def nms(boxes: np.ndarray, scores: np.ndarray, iou: float) -> np.ndarray:
    """Indices kept by greedy NMS (OpenCV's)."""
    if len(boxes) == 0:
        return np.zeros(0, dtype=np.int64)
    xywh = np.column_stack([boxes[:, :2], boxes[:, 2:] - boxes[:, :2]]).astype(np.float64)
    kept = cv2.dnn.NMSBoxes(xywh.tolist(), scores.astype(float).tolist(), 0.0, iou)
    return np.asarray(kept, dtype=np.int64).reshape(-1)


def tile_windows(width: int, height: int, count: int) -> list[tuple[int, int, int, int]]:
    """(x0, y0, w, h) crops: the whole image, or ``count`` overlapping squares across a wide one."""
    side = min(width, height)
    if count <= 1 or width <= side:
        return [(0, 0, width, height)]
    starts = np.linspace(0, width - side, count).round().astype(int)
    return [(int(x), 0, side, side) for x in starts]


@dataclass
class RawDetections:
    """A model's output for one crop, in that crop's pixels, before class mapping."""

    boxes: np.ndarray                     # (N, 4) x0 y0 x1 y1
    scores: np.ndarray                    # (N,)
    class_ids: np.ndarray                 # (N,) into the label list
    masks: list[np.ndarray | None] | None = None  # per box, boolean (crop h, crop w); a weak one's None
    mask_coefficients: np.ndarray | None = None  # YOLOv8-seg: (N, 32) weights of the prototypes

    def subset(self, keep: np.ndarray) -> "RawDetections":
        index = np.flatnonzero(keep)
        return RawDetections(self.boxes[index], self.scores[index], self.class_ids[index],
                             [self.masks[i] for i in index] if self.masks is not None else None,
                             self.mask_coefficients[index] if self.mask_coefficients is not None else None)


TWO_WHEELER = "@two_wheeler"  # class-map target: a bicycle or motorbike, a Cyclist with a rider


class ImageModel:
    """An ONNX image model; ``ImageModel(config)(image_rgb)`` -> ImageLabels."""

    def __init__(self, config: SegmentationConfig) -> None:
        import onnxruntime as ort

        path = Path(config.model_path)
        if not config.model_path or not path.is_file():
            raise ModelError(f"model file not found: {config.model_path or '(none configured)'}")
        options = ort.SessionOptions()
        options.intra_op_num_threads = max(1, int(config.threads))
        options.inter_op_num_threads = 1
        try:
            self.session = ort.InferenceSession(str(path), options, providers=["CPUExecutionProvider"])
        except Exception as error:  # onnxruntime raises its own types for unreadable graphs
            raise ModelError(f"{path}: not a readable ONNX model ({error})") from error
        inputs, outputs = self.session.get_inputs(), self.session.get_outputs()
        self.input_name = inputs[0].name
        detected = recognise_format([i.shape for i in inputs], [o.shape for o in outputs])
        self.format = detected if config.model_format in ("", "auto") else config.model_format
        if self.format not in FORMATS:
            raise ModelError(f"unknown model_format {self.format!r} (one of {', '.join(FORMATS)} or auto)")
        shape = inputs[0].shape
        spatial = [d if isinstance(d, int) and d > 0 else 640 for d in shape[-2:]]
        self.input_hw = (spatial[0], spatial[1])
        self.config = config
        sidecar = path.with_suffix(".labels")  # a model may name its classes beside itself
        self.labels = load_labels(config.labels_path or (sidecar if sidecar.is_file() else ""))
        self.class_map = load_class_map(config.class_map_path)
        self.name = path.name

    # ----------------------------------------------------------------- entry
    def __call__(self, image_rgb: np.ndarray) -> ImageLabels:
        image_rgb = np.ascontiguousarray(image_rgb[..., :3], dtype=np.uint8)
        if self.format == "semantic":
            return self._semantic(image_rgb)
        height, width = image_rgb.shape[:2]
        parts, windows = [], tile_windows(width, height, self.config.tiles)
        for x0, y0, w, h in windows:
            raw = self._detect(image_rgb[y0:y0 + h, x0:x0 + w])
            raw.boxes = raw.boxes + np.array([x0, y0, x0, y0], dtype=np.float32)
            if raw.masks is not None:
                raw.masks = [None if m is None else _paste(m, (x0, y0), (height, width)) for m in raw.masks]
            parts.append(raw)
        # the weak are evidence only: no masks were made for them, and no stitching is needed
        weak = self._named([p.subset(p.scores < self.config.score_threshold) for p in parts])
        parts = [p.subset(p.scores >= self.config.score_threshold) for p in parts]
        if len(windows) > 1:
            # each tile's own duplicates go first, or the joins would chain through them
            parts = [stitch_tiles([_class_nms(p, self.config.nms_iou) for p in parts], windows, width)]
        return ImageLabels(detections=self._merge(parts), weak_detections=weak)

    # ----------------------------------------------------------------- detectors
    def _detect(self, crop_rgb: np.ndarray) -> RawDetections:
        if self.format == "yolox":
            return self._yolox(crop_rgb)
        if self.format in ("yolov8", "yolov8-seg"):
            return self._yolov8(crop_rgb)
        return self._maskrcnn(crop_rgb)

    def _run(self, tensor: np.ndarray) -> list[np.ndarray]:
        return self.session.run(None, {self.input_name: tensor})

    def _yolox(self, crop_rgb: np.ndarray) -> RawDetections:
        h, w = self.input_hw
        padded, scale, _ = letterbox(crop_rgb[..., ::-1], (w, h), centred=False)
        out = self._run(padded.transpose(2, 0, 1)[None].astype(np.float32))[0][0]
        grids, strides = [], []
        for stride in (8, 16, 32):
            gy, gx = np.meshgrid(np.arange(h // stride), np.arange(w // stride), indexing="ij")
            grids.append(np.stack([gx.ravel(), gy.ravel()], axis=1))
            strides.append(np.full(gx.size, stride))
        grid, stride = np.concatenate(grids), np.concatenate(strides)[:, None]
        if len(grid) != len(out):
            raise ModelError(f"YOLOX output has {len(out)} anchors, {len(grid)} expected for {w}x{h}")
        centre = (out[:, :2] + grid) * stride
        size = np.exp(np.clip(out[:, 2:4], -10, 10)) * stride
        class_scores = out[:, 5:] * out[:, 4:5]
        return self._select(np.hstack([centre - size / 2, centre + size / 2]) / scale, class_scores)

    def _yolov8(self, crop_rgb: np.ndarray) -> RawDetections:
        h, w = self.input_hw
        padded, scale, (dx, dy) = letterbox(crop_rgb, (w, h), centred=True)
        outputs = self._run((padded.transpose(2, 0, 1)[None] / 255.0).astype(np.float32))
        table = outputs[0][0].T  # (anchors, 4 + C [+ 32])
        classes = len(self.labels) if self.format == "yolov8-seg" else table.shape[1] - 4
        centre, size = table[:, :2], table[:, 2:4]
        boxes = (np.hstack([centre - size / 2, centre + size / 2]) - [dx, dy, dx, dy]) / scale
        raw = self._select(boxes, table[:, 4:4 + classes], coefficients=table[:, 4 + classes:])
        if self.format == "yolov8-seg":
            raw.masks = self._yolov8_masks(raw, outputs[1][0], scale, (dx, dy), crop_rgb.shape[:2])
        return raw

    def _yolov8_masks(self, raw: RawDetections, protos: np.ndarray, scale: float, pad: tuple[int, int],
                      crop_hw: tuple[int, int]) -> list[np.ndarray | None]:
        h, w = self.input_hw
        count, mh, mw = protos.shape
        logits = raw.mask_coefficients @ protos.reshape(count, -1)
        masks = []
        for box, logit, score in zip(raw.boxes, logits, raw.scores):
            if score < self.config.score_threshold:
                masks.append(None)  # a weak detection: evidence of a box, no mask wanted
                continue
            full = cv2.resize(expit(logit).reshape(mh, mw).astype(np.float32), (w, h))
            dx, dy = pad
            content = full[dy:dy + int(round(crop_hw[0] * scale)), dx:dx + int(round(crop_hw[1] * scale))]
            mask = cv2.resize(content, (crop_hw[1], crop_hw[0])) > 0.5
            x0, y0, x1, y1 = np.clip(box, 0, [crop_hw[1], crop_hw[0], crop_hw[1], crop_hw[0]]).astype(int)
            inside = np.zeros_like(mask)
            inside[y0:y1, x0:x1] = True
            masks.append(mask & inside)
        return masks

    def _maskrcnn(self, crop_rgb: np.ndarray) -> RawDetections:
        height, width = crop_rgb.shape[:2]
        # the zoo model takes any size whose sides are multiples of 32
        ph, pw = int(np.ceil(height / 32) * 32), int(np.ceil(width / 32) * 32)
        tensor = np.zeros((3, ph, pw), dtype=np.float32)
        tensor[:, :height, :width] = (crop_rgb[..., ::-1].astype(np.float32) - CAFFE_MEANS_BGR).transpose(2, 0, 1)
        boxes, labels, scores, masks = self._run(tensor)[:4]
        keep = scores >= self._lowest_score
        boxes, labels, scores, masks = boxes[keep], labels[keep].astype(int) - 1, scores[keep], masks[keep]
        pasted = []
        for box, small, score in zip(boxes, masks, scores):
            if score < self.config.score_threshold:
                pasted.append(None)  # a weak detection: evidence of a box, no mask wanted
                continue
            x0, y0, x1, y1 = np.clip(np.round(box), 0, [width, height, width, height]).astype(int)
            full = np.zeros((height, width), dtype=bool)
            if x1 > x0 and y1 > y0:
                full[y0:y1, x0:x1] = cv2.resize(small[0].astype(np.float32), (x1 - x0, y1 - y0)) > 0.5
            pasted.append(full)
        return RawDetections(boxes.astype(np.float32), scores.astype(np.float32), labels, pasted)

    def _select(self, boxes: np.ndarray, class_scores: np.ndarray,
                coefficients: np.ndarray | None = None) -> RawDetections:
        class_ids = np.argmax(class_scores, axis=1)
        scores = class_scores[np.arange(len(class_scores)), class_ids]
        keep = scores >= self._lowest_score
        return RawDetections(boxes[keep].astype(np.float32), scores[keep].astype(np.float32), class_ids[keep],
                             mask_coefficients=coefficients[keep] if coefficients is not None else None)

    @property
    def _lowest_score(self) -> float:
        return min(self.config.score_threshold, self.config.weak_score_threshold)

    # ----------------------------------------------------------------- merging
    def _merge(self, parts: list[RawDetections]) -> list[Detection]:
        return riders_to_cyclists(_suppress_across_classes(self._named(parts), self.config.cross_class_iou))

    def _named(self, parts: list[RawDetections]) -> list[Detection]:
        """The parts' boxes after class-aware NMS, as the annotation classes they map to."""
        boxes = np.vstack([p.boxes for p in parts]) if parts else np.zeros((0, 4))
        scores = np.concatenate([p.scores for p in parts]) if parts else np.zeros(0)
        class_ids = np.concatenate([p.class_ids for p in parts]) if parts else np.zeros(0, dtype=int)
        masks = [m for p in parts for m in (p.masks or [None] * len(p.boxes))]
        detections = []
        for k in class_nms(boxes, scores, class_ids, self.config.nms_iou):
            name = self.labels[class_ids[k]] if 0 <= class_ids[k] < len(self.labels) else str(class_ids[k])
            target = self.class_map.get(name)
            if target is not None:
                detections.append(Detection(boxes[k].copy(), target, float(scores[k]), masks[k], name))
        return detections

    # ----------------------------------------------------------------- semantic
    def _semantic(self, image_rgb: np.ndarray) -> ImageLabels:
        h, w = self.input_hw
        resized = cv2.resize(image_rgb, (w, h), interpolation=cv2.INTER_LINEAR).astype(np.float32) / 255.0
        if self.config.normalize:
            resized = (resized - IMAGENET_MEAN) / IMAGENET_STD
        logits = self._run(resized.transpose(2, 0, 1)[None].astype(np.float32))[0][0]
        height, width = image_rgb.shape[:2]
        upsampled = np.stack([cv2.resize(c, (width, height), interpolation=cv2.INTER_LINEAR) for c in logits])
        upsampled -= upsampled.max(axis=0, keepdims=True)
        probability = np.exp(upsampled)
        probability /= probability.sum(axis=0, keepdims=True)
        best = probability.argmax(axis=0)
        names = [self.labels[c] if c < len(self.labels) else str(c) for c in range(len(logits))]
        targets = [self.class_map.get(n) for n in names]
        classes = tuple(sorted({t for t in targets if t and not t.startswith("@")}))
        lookup = np.array([classes.index(t) if t in classes else -1 for t in targets])
        class_map = lookup[best]
        score = probability.max(axis=0)
        class_map[score < self.config.score_threshold] = -1
        objectness = probability[lookup >= 0].sum(axis=0)
        return ImageLabels(class_map=class_map, score_map=score.astype(np.float32), classes=classes,
                           object_map=objectness.astype(np.float32))


def class_nms(boxes: np.ndarray, scores: np.ndarray, class_ids: np.ndarray, iou: float) -> np.ndarray:
    """Indices kept by greedy NMS within each class, class by class (ascending id)."""
    kept = [index[nms(boxes[index], scores[index], iou)]
            for index in (np.flatnonzero(class_ids == c) for c in np.unique(class_ids))]
    return np.concatenate(kept) if kept else np.zeros(0, dtype=np.int64)


def _class_nms(raw: RawDetections, iou: float) -> RawDetections:
    """``raw`` without the boxes class-aware NMS drops, in their order."""
    kept = np.sort(class_nms(raw.boxes, raw.scores, raw.class_ids, iou))
    return RawDetections(raw.boxes[kept], raw.scores[kept], raw.class_ids[kept],
                         [raw.masks[k] for k in kept] if raw.masks is not None else None)


def stitch_tiles(parts: list[RawDetections], windows: list[tuple[int, int, int, int]], image_width: int,
                 config: StitchConfig = StitchConfig()) -> RawDetections:
    """The tiles' detections (full-image pixels) as one set, each object the tile edges cut
    into pieces joined into one detection: the pieces' union box, best score and masks."""
    pieces = [Piece(box, int(class_id), (x0, x0 + w))
              for part, (x0, _, w, _) in zip(parts, windows) for box, class_id in zip(part.boxes, part.class_ids)]
    scores = np.concatenate([p.scores for p in parts])
    masks = [m for p in parts for m in (p.masks or [None] * len(p.boxes))]
    groups = stitched_groups(pieces, image_width, config)
    boxes = np.array([union_box(np.array([pieces[k].box_xyxy for k in group])) for group in groups],
                     dtype=np.float32).reshape(-1, 4)
    joined_masks = None
    if any(m is not None for m in masks):
        joined_masks = [np.logical_or.reduce([masks[k] for k in group if masks[k] is not None]) for group in groups]
    return RawDetections(boxes, np.array([scores[group].max() for group in groups], dtype=np.float32),
                         np.array([pieces[group[0]].class_id for group in groups], dtype=int), joined_masks)


def _suppress_across_classes(detections: list[Detection], iou: float) -> list[Detection]:
    if len(detections) < 2:
        return detections
    boxes = np.array([d.box_xyxy for d in detections])
    scores = np.array([d.score for d in detections])
    two_wheelers = np.array([d.cls == TWO_WHEELER for d in detections])
    # riders overlap their bicycles by design: two-wheelers stay out of this
    kept = set(np.flatnonzero(~two_wheelers)[nms(boxes[~two_wheelers], scores[~two_wheelers], iou)].tolist())
    return [d for k, d in enumerate(detections) if k in kept or two_wheelers[k]]


def _paste(mask: np.ndarray, offset: tuple[int, int], full_hw: tuple[int, int]) -> np.ndarray:
    full = np.zeros(full_hw, dtype=bool)
    x0, y0 = offset
    full[y0:y0 + mask.shape[0], x0:x0 + mask.shape[1]] = mask
    return full


def riders_to_cyclists(detections: list[Detection], min_overlap: float = 0.3) -> list[Detection]:
    """A person over a bicycle or motorbike is one Cyclist (union box and mask); a two-wheeler
    without a rider is not an annotation class and is dropped."""
    wheels = [d for d in detections if d.cls == TWO_WHEELER]
    out = [d for d in detections if d.cls != TWO_WHEELER]
    used: set[int] = set()
    for person in [d for d in out if d.cls == "Pedestrian"]:
        best, best_overlap = None, min_overlap
        for k, wheel in enumerate(wheels):
            overlap = (image_box_intersection(person.box_xyxy, wheel.box_xyxy)
                       / max(image_box_area(wheel.box_xyxy), 1e-6))
            if k not in used and overlap >= best_overlap:
                best, best_overlap = k, overlap
        if best is None:
            continue
        used.add(best)
        wheel = wheels[best]
        person.cls = "Cyclist"
        person.box_xyxy = np.concatenate([np.minimum(person.box_xyxy[:2], wheel.box_xyxy[:2]),
                                          np.maximum(person.box_xyxy[2:], wheel.box_xyxy[2:])])
        if person.mask is not None and wheel.mask is not None:
            person.mask = person.mask | wheel.mask
        person.score = max(person.score, wheel.score)
    return out
