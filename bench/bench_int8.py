"""The network in int8 against float32, for both shipped models: blob precision / recall / F1 on real
photos no model was trained on (the held-out apple trees of the shipped model's split, and the
pears), at the fruit size of a 1280x960 frame (0.45x the tiles), the int8 network calibrated on 4
tiles of each tree as a sequence is on 4 of its frames; and the network's time on one 1248x936 frame.

    python -m bench int8 [--models fast accurate] [--repeats 10]
"""

from __future__ import annotations

import argparse

import numpy as np

from bench.common import apple_split, pear_items, per_call_ms
from fruitapp.core.config import SegmentConfig
from fruitapp.metrics.detection import DetectionMetrics, match_detections
from fruitapp.segment.blobs import blobs_from_probability
from fruitapp.segment.infer import load_model, spread_sample
from fruitapp.segment.network import Network, int8_engine
from fruitapp.segment.samples import load_samples, scaled_bgr

FRAME_SCALE = 0.45
SEGMENT = SegmentConfig()


def blob_metrics(net: Network, samples, threshold: float, int8: bool) -> DetectionMetrics:
    """Blob metrics over ``samples``, each tree's int8 network calibrated on 4 of its own tiles."""
    total = DetectionMetrics(0, 0, 0)
    by_tree: dict[str, list] = {}
    for s in samples:
        by_tree.setdefault(s.group, []).append(s)
    for group in by_tree.values():
        images = [scaled_bgr(s, FRAME_SCALE) for s in group]
        if int8:
            net.calibrate([images[i] for i in spread_sample(range(len(images)), 4)])
        for image, s in zip(images, group):
            prob = net.probability(image, image.shape[:2], int8=int8)
            found = blobs_from_probability(prob, threshold=threshold, min_area_px=SEGMENT.min_area_px,
                                           split_touching=SEGMENT.split_touching, min_radius_px=SEGMENT.min_radius_px)
            total = total + match_detections(found.centers, found.boxes, found.scores, s.boxes * FRAME_SCALE)
    return total


def network_ms(net: Network, frame: np.ndarray, int8: bool, repeats: int) -> float:
    return per_call_ms(lambda: net.probability(frame, frame.shape[:2], int8=int8), repeats)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--models", nargs="+", default=["fast", "accurate"])
    parser.add_argument("--repeats", type=int, default=10)
    args = parser.parse_args()
    _, test_items, test_trees = apple_split()
    sets = {f"apples, {len(test_trees)} held-out trees": load_samples(test_items),
            "pears, 12 photos": load_samples(pear_items())}
    rng = np.random.default_rng(0)
    frame = rng.integers(0, 256, (936, 1248, 3), dtype=np.uint8)
    print(f"2 threads, int8 engine {int8_engine()}\n")
    print("| model | network | data | fruit | precision | recall | F1 | ms a 1248x936 frame |")
    print("| --- | --- | --- | ---: | ---: | ---: | ---: | ---: |")
    runs_in_int8: list[str] = []
    for name in args.models:
        loaded = load_model(name)
        threshold = float(loaded.card.get("threshold", 0.5))
        runs_in_int8.append(f"{name} {'yes' if loaded.model.runs_in_int8 else 'no (float32 always)'}")
        loaded.model.runs_in_int8 = True  # quantized whatever the model's own choice: this table is what it rests on
        net = Network(loaded.model, "int8", threads=2)
        net.calibrate([frame])
        ms = {int8: network_ms(net, frame, int8, args.repeats) for int8 in (False, True)}
        for data, samples in sets.items():
            fruit = sum(len(s.boxes) for s in samples)
            for int8 in (False, True):
                m = blob_metrics(net, samples, threshold, int8)
                print(f"| {name} | {'int8' if int8 else 'float32'} | {data} | {fruit} | {m.precision:.3f} | "
                      f"{m.recall:.3f} | {m.f1:.3f} | {ms[int8]:.0f} |", flush=True)
    print(f"\nRuns in int8 where `segment.precision` asks for it (`SegmentationNet.runs_in_int8`): {'; '.join(runs_in_int8)}.")


if __name__ == "__main__":
    main()
