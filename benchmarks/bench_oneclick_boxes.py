"""One-click boxes beside the paper's: the same click, ground and cluster, two box fits.

The paper's fit (LATTE, after Zhang et al. 2017) is the L-shape search and the four edges
from the points' extremes, the bottom on the local ground and the top at the highest point:
``BoxFitConfig(complete_extent=False, face_on_symmetry=False, outline_heading_classes=())``.
latte_ros completes partial views to the class's size where the scan could not see, turns
face-on vehicles until their outline is symmetric, searches a truck's heading on its outline,
and lays a cyclist along its bicycle. Per class: mean BEV IoU and the
operations a person still needs, on the real KITTI object frames and on the synthetic street
as a 64-, 32- and 16-beam LiDAR sees it; then the IoU ratio of latte_ros to the paper's fit.
Run: .venv/bin/python benchmarks/bench_oneclick_boxes.py
"""

from __future__ import annotations

from pathlib import Path

from latte_ros.boxfit import BoxFitConfig
from latte_ros.datasets.kitti import KittiObject
from latte_ros.datasets.synthetic import Synthetic, SyntheticConfig
from latte_ros.evaluation import evaluate_oneclick
from latte_ros.oneclick import OneClickConfig

SHARED = Path(__file__).resolve().parents[2] / "shared" / "data"
FITS = {"latte_ros": OneClickConfig(),
        "paper": OneClickConfig(boxfit=BoxFitConfig(complete_extent=False, face_on_symmetry=False,
                                                   outline_heading_classes=()))}


def compare(name: str, dataset_of) -> None:
    results = {fit: evaluate_oneclick(dataset_of(), config) for fit, config in FITS.items()}
    classes = sorted(results["latte_ros"]["classes"]) + ["overall"]
    for cls in classes:
        rows = {fit: (result["overall"] if cls == "overall" else result["classes"][cls]) for fit, result in results.items()}
        ours, theirs = rows["latte_ros"], rows["paper"]
        ratio = ours["mean_bev_iou"] / theirs["mean_bev_iou"] if theirs["mean_bev_iou"] > 0 else float("inf")
        print(f"{name:<18} {cls:<10} n {ours['instances']:4d}  BEV IoU latte_ros {ours['mean_bev_iou']:.3f} "
              f"paper {theirs['mean_bev_iou']:.3f} (ratio {ratio:.2f}x)  ops {ours['ops_per_instance']:.2f} "
              f"vs {theirs['ops_per_instance']:.2f}")


def main() -> None:
    if (SHARED / "kitti_object").is_dir():
        compare("KITTI object", lambda: KittiObject(SHARED / "kitti_object"))
    else:
        print(f"{SHARED / 'kitti_object'} not found: the KITTI rows are skipped")
    for beams in (64, 32, 16):
        compare(f"synthetic {beams} beams", lambda beams=beams: Synthetic(SyntheticConfig(frames=10, seed=13, beams=beams)))


if __name__ == "__main__":
    main()
