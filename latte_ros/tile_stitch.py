"""One object that tile edges cut into pieces, made whole again before NMS.

A detector run on overlapping tiles sees an object wider than the overlap in no tile whole:
each tile boxes the part it holds, up to its edge. Their IoU is often under the NMS
threshold, so both survived as two objects (on KITTI's 1242 px frames, a car 9 m ahead was
two cars, each given half its points). Pieces are joined into their union when:

- they are of one class, from different tiles that overlap, at about the same rows
  (``min_row_iou``), and they overlap;
- and at least one piece is cut: it ends within ``edge_px`` of an inner tile edge, facing
  the other piece;
- and the other piece goes on past that cut edge. It is either cut itself, on its own
  tile's facing edge, and both cover all of the tiles' overlap (one object spans it); or it
  is whole and ends where the cut piece does on the uncut side. Both within
  ``end_tolerance`` of a piece's width. The second case is a tile that saw the whole object
  beside one that saw a part.

Two different objects in a row, the nearer hiding part of the farther, are not joined. The
farther one's box is lower in the image, and it ends elsewhere than the nearer one's.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.cluster.hierarchy import DisjointSet


@dataclass(frozen=True)
class StitchConfig:
    edge_px: float = 2.0          # a box ending this near an inner tile edge is cut there
    min_row_iou: float = 0.6      # rows (y extents) two pieces of one object share, IoU
    end_tolerance: float = 0.15   # of the whole piece's width: how near the pieces' uncut ends lie


@dataclass
class Piece:
    """One detection in full-image pixels, with the tile (x0, x1) that saw it."""

    box_xyxy: np.ndarray
    class_id: int
    tile_x: tuple[int, int]


def _row_iou(a: np.ndarray, b: np.ndarray) -> float:
    inter = min(a[3], b[3]) - max(a[1], b[1])
    union = max(a[3], b[3]) - min(a[1], b[1])
    return float(inter / union) if union > 0 and inter > 0 else 0.0


def _cut(piece: Piece, image_width: int, edge_px: float) -> tuple[bool, bool]:
    """(cut on the left, cut on the right): ends at an edge of its tile that is not the image's."""
    x0, _, x1, _ = piece.box_xyxy
    left, right = piece.tile_x
    return (left > edge_px and x0 <= left + edge_px,
            right < image_width - edge_px and x1 >= right - edge_px)


def same_object(a: Piece, b: Piece, image_width: int, config: StitchConfig = StitchConfig()) -> bool:
    """Whether two tiles' boxes are pieces of one object the tile edges cut."""
    if a.class_id != b.class_id or a.tile_x == b.tile_x:
        return False
    if _row_iou(a.box_xyxy, b.box_xyxy) < config.min_row_iou:
        return False
    if a.tile_x[0] > b.tile_x[0]:
        a, b = b, a  # a's tile is the left one
    (ax0, _, ax1, _), (bx0, _, bx1, _) = a.box_xyxy, b.box_xyxy
    if b.tile_x[0] >= a.tile_x[1] or bx0 >= ax1:
        return False  # tiles that do not overlap, or pieces that do not
    _, a_cut_right = _cut(a, image_width, config.edge_px)
    b_cut_left, _ = _cut(b, image_width, config.edge_px)
    if a_cut_right and b_cut_left:
        # the object spans both tiles' overlap, so each piece covers all of it
        return bool(ax0 <= b.tile_x[0] + config.end_tolerance * (ax1 - ax0)
                    and bx1 >= a.tile_x[1] - config.end_tolerance * (bx1 - bx0))
    if a_cut_right:  # b may have seen the whole object: it goes on past a's cut, from a's left end
        return bool(bx1 > ax1 + config.edge_px and abs(ax0 - bx0) <= config.end_tolerance * (bx1 - bx0))
    if b_cut_left:
        return bool(ax0 < bx0 - config.edge_px and abs(ax1 - bx1) <= config.end_tolerance * (ax1 - ax0))
    return False


def stitched_groups(pieces: list[Piece], image_width: int, config: StitchConfig = StitchConfig()) -> list[list[int]]:
    """Indices of ``pieces`` grouped by object (a piece alone is its own group), in order."""
    groups = DisjointSet(range(len(pieces)))
    for i in range(len(pieces)):
        for j in range(i + 1, len(pieces)):
            if same_object(pieces[i], pieces[j], image_width, config):
                groups.merge(i, j)
    return sorted((sorted(s) for s in groups.subsets()), key=lambda s: s[0])


def union_box(boxes_xyxy: np.ndarray) -> np.ndarray:
    return np.array([*boxes_xyxy[:, :2].min(axis=0), *boxes_xyxy[:, 2:].max(axis=0)], dtype=boxes_xyxy.dtype)
