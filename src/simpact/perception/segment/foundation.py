"""The foundation-model plug-in: a text-prompted detector and a box-prompted mask model (GroundingDINO + SAM2)."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np

from simpact.core.observation import Observation
from simpact.errors import ConfigError, PerceptionError
from simpact.perception.objects import ObjectQuery
from simpact.perception.segment.protocol import Segment

# --- foundation-model plug-in ------------------------------------------------------------------------------
# A detector maps (rgb, text prompts) to [(prompt index, box xyxy pixels, score)], a mask predictor maps
# (rgb, box) to an (H, W) bool mask. GroundingDINO + SAM2 is one such pair.
Detector = Callable[[np.ndarray, Sequence[str]], Sequence[tuple[int, tuple[float, float, float, float], float]]]


MaskPredictor = Callable[[np.ndarray, tuple[float, float, float, float]], np.ndarray]


class FoundationSegmenter:
    """Open-vocabulary segmentation from a text-prompted detector and a box-prompted mask model.

    For each query, the best-scoring box is turned into a mask (for a plural group query, every box above
    ``min_score`` that is not the box of another query, one member each); pixels with no valid depth are
    dropped (the mask feeds 3D steps). Build one with :func:`load_grounded_sam2` or pass your own callables.
    """

    def __init__(self, detector: Detector, mask_predictor: MaskPredictor, min_score: float = 0.25):
        self.detector, self.mask_predictor, self.min_score = detector, mask_predictor, min_score

    def segment(self, observation: Observation, queries: Sequence[ObjectQuery]) -> tuple[Segment, ...]:
        prompts = [q.name for q in queries]
        best: dict[int, tuple[tuple[float, float, float, float], float]] = {}
        group: dict[int, list[tuple[tuple[float, float, float, float], float]]] = {}
        for qi, raw_box, score in self.detector(observation.rgb, prompts):
            x0, y0, x1, y1 = (float(v) for v in raw_box)
            box = (x0, y0, x1, y1)
            if score < self.min_score:
                continue
            if queries[qi].plural:
                group.setdefault(qi, []).append((box, float(score)))
            elif qi not in best or score > best[qi][1]:
                best[qi] = (box, float(score))
        out = []
        valid = np.isfinite(observation.depth_m)

        def mask_of(box):
            m = np.asarray(self.mask_predictor(observation.rgb, box), bool)
            if m.shape != valid.shape:
                raise PerceptionError(f"mask predictor returned shape {m.shape}, expected {valid.shape}")
            return m & valid

        for qi, (box, score) in sorted(best.items()):
            out.append(Segment(prompts[qi], mask_of(box), score))
        taken = [b for b, _ in best.values()]
        for qi, hits in sorted(group.items()):
            k = 0
            for box, score in sorted(hits, key=lambda h: -h[1]):
                if any(_iou(box, t) > 0.5 for t in taken) or k >= queries[qi].max_members:
                    continue
                taken.append(box)
                out.append(Segment(prompts[qi], mask_of(box), score, member=k))
                k += 1
        return tuple(out)


def _iou(a: tuple[float, float, float, float], b: tuple[float, float, float, float]) -> float:
    """Intersection over union of two xyxy boxes."""
    w = max(0.0, min(a[2], b[2]) - max(a[0], b[0]))
    h = max(0.0, min(a[3], b[3]) - max(a[1], b[1]))
    inter = w * h
    union = (a[2] - a[0]) * (a[3] - a[1]) + (b[2] - b[0]) * (b[3] - b[1]) - inter
    return inter / union if union > 0 else 0.0


def load_grounded_sam2(checkpoint_dir: str | Path, device: str = "cpu") -> FoundationSegmenter:
    """GroundingDINO (transformers format) + SAM2 from local files only; no download is ever attempted.

    ``checkpoint_dir`` must hold ``grounding-dino/`` (a transformers model folder), ``sam2.pt`` and
    ``sam2.yaml``. Needs the ``foundation`` extra (torch, transformers, sam2).
    """
    from simpact._optional import require

    d = Path(checkpoint_dir)
    need = [d / "grounding-dino", d / "sam2.pt", d / "sam2.yaml"]
    missing = [str(p) for p in need if not p.exists()]
    if missing:
        raise ConfigError(f"GroundedSAM2 checkpoint folder lacks {missing}; put the weights there (no downloads)")
    torch = require("torch", "GroundedSAM2")
    transformers = require("transformers", "GroundedSAM2")
    build_sam = require("sam2.build_sam", "GroundedSAM2")
    predictor_mod = require("sam2.sam2_image_predictor", "GroundedSAM2")
    proc = transformers.AutoProcessor.from_pretrained(d / "grounding-dino", local_files_only=True)
    det = transformers.AutoModelForZeroShotObjectDetection.from_pretrained(
        d / "grounding-dino", local_files_only=True
    ).to(device)
    sam = predictor_mod.SAM2ImagePredictor(
        build_sam.build_sam2(str(d / "sam2.yaml"), str(d / "sam2.pt"), device=device)
    )

    def detector(rgb, prompts):
        text = ". ".join(p.lower() for p in prompts) + "."
        inputs = proc(images=rgb, text=text, return_tensors="pt").to(device)
        with torch.no_grad():
            outputs = det(**inputs)
        res = proc.post_process_grounded_object_detection(
            outputs, inputs.input_ids, threshold=0.25, text_threshold=0.25, target_sizes=[rgb.shape[:2]]
        )[0]
        hits = []
        for box, score, label in zip(res["boxes"].tolist(), res["scores"].tolist(), res["labels"], strict=False):
            qi = next((i for i, p in enumerate(prompts) if p.lower() in str(label) or str(label) in p.lower()), None)
            if qi is not None:
                hits.append((qi, tuple(box), float(score)))
        return hits

    def predictor(rgb, box):
        sam.set_image(rgb)
        masks, _, _ = sam.predict(box=np.asarray(box)[None], multimask_output=False)
        return np.asarray(masks[0]) > 0.5

    return FoundationSegmenter(detector, predictor)
