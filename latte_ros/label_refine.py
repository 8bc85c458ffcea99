"""Once a run is done, its labels refined over the whole run: every machine track takes one
class and size (``track_consensus``), then is carried back over the frames before its first
box (``track_backfill``). Kept apart from ``recording``: the label recorder node writes
frames and never refines, and the backfill's fitting (scipy) would cost it ~50 MiB."""

from __future__ import annotations

from typing import Callable

import numpy as np

from latte_ros.recording import LabelStore
from latte_ros.track_backfill import BACKFILL_SOURCE, BackfillConfig, backfill, without_backfill
from latte_ros.track_consensus import ConsensusConfig, apply_consensus


def refine_labels(store: LabelStore, consensus: ConsensusConfig | None = ConsensusConfig(),
                  backfill_config: BackfillConfig | None = None,
                  points_of: Callable[[int], np.ndarray | None] | None = None) -> tuple[int, int, int]:
    """Consensus, then backfill (which needs ``points_of(frame)``, the frame's finite xyz).
    Both start from what the tracker wrote, so running this again gives the same labels.
    Rewrites the frames that change, each atomically; returns (boxes that changed, boxes
    carried back, boxes dropped: those of tracks too weakly confirmed,
    ``ConsensusConfig.min_confirmed_frames``)."""
    current = store.by_frame()
    refined = without_backfill(current)
    dropped = 0
    if consensus is not None:
        before = sum(len(records) for records in refined.values())
        refined = apply_consensus(refined, consensus)
        dropped = before - sum(len(records) for records in refined.values())
    if backfill_config is not None and points_of is not None:
        refined = backfill(refined, points_of, backfill_config, store.done)
    changed = 0
    for frame, records in refined.items():
        differing = abs(len(records) - len(current[frame])) + sum(
            a != b or a.extra != b.extra for a, b in zip(records, current[frame]))
        if differing:
            store.write_label_files(frame, records)
            changed += differing
    store.write_tracking()
    added = sum(r.source == BACKFILL_SOURCE and r not in current[frame]
                for frame, records in refined.items() for r in records)
    return changed, added, dropped
