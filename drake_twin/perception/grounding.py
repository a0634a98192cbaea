"""Grounding: match each object of a :class:`TaskSpec` to one observed :class:`Segment`.

Every (ref, segment) pair gets a score, a product of factors in [0, 1]:

* **colour**: the fraction of the segment's pixels whose palette name is the ref's
  colour, compatible names counting partly (white 0.8 grey: shaded white reads grey),
  saturating at half the pixels; below ``min_colour_fraction`` the pair is incompatible.
* **shape**: the noun's prior over the segmenter's shape classes (:data:`NOUN_PRIORS`:
  cup → container or cylinder, cube → box, banana → elongated, lemon → sphere ...);
  unknown nouns ("toy", "object") carry no shape information. Below
  ``min_shape_prior`` incompatible.
* **size**: the noun's plausible range of the largest extent (a 25 cm "cube" is not
  one); soft outside, incompatible far outside.
* **attributes**: "wooden" (brown / orange / yellow pixels), and relative words among
  the compatible candidates: "long" (footprint aspect), "big"/"large", "small"/"little",
  "tall", "flat"/"short". Other words ("cutlery") are ignored and reported.
* **qualifier** (left, right, front, back, middle, nearest, farthest, biggest,
  smallest): among the compatible candidates the extreme one gets 1, the others
  ``exp(-gap / scale)`` (``qualifier_scale`` metres, or a log-volume scale for sizes).

Spatial frame of the qualifiers: **as seen from the base camera**. left / right are
the image's left / right (the camera's +x axis, ``X_WC[:3, 0]``); front / back are
nearer to / farther from the camera (camera-frame depth of the segment centre);
middle is the candidate closest to the median image-x; nearest / farthest measure the
horizontal distance from the world origin, which is the robot base in a robot
Episode (and the camera in captures whose world is the camera frame).

All refs are assigned jointly by the Hungarian method (maximum total log-score), so
two refs never share a segment and "the two boxes" lands on two different boxes.
A ref (or a group of identical refs) is **ambiguous** when forbidding one of its
segments still leaves an assignment within a factor ``ambiguity_ratio`` of the best;
**absent** when no compatible segment is left for it. Both raise a
:class:`~drake_twin.errors.GroundingError` that lists every segment seen.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field

import numpy as np

from drake_twin.errors import GroundingError
from drake_twin.perception.segment import Segment
from drake_twin.perception.taskspec import ObjectRef, TaskSpec

__all__ = ["GroundingConfig", "GroundedObject", "Grounding", "NOUN_PRIORS", "ground_taskspec", "score_refs",
           "describe_segments"]

log = logging.getLogger(__name__)

_SHAPES = ("box", "cylinder", "sphere", "elongated", "container")
# (box, cylinder, sphere, elongated, container) priors and (min, max) largest extent in metres.
_CUP = ((0.3, 0.9, 0.25, 0.05, 1.0), (0.04, 0.20))
_CAN = ((0.3, 1.0, 0.25, 0.3, 0.9), (0.04, 0.30))
_BIN = ((0.6, 0.6, 0.2, 0.25, 1.0), (0.08, 0.70))
_BOX = ((1.0, 0.4, 0.2, 0.6, 0.8), (0.03, 0.70))
_CUBE = ((1.0, 0.4, 0.3, 0.05, 0.3), (0.015, 0.10))
_LONG = ((0.4, 0.4, 0.05, 1.0, 0.05), (0.08, 0.40))
_ROUND = ((0.3, 0.6, 1.0, 0.05, 0.25), (0.025, 0.15))
_PLATE = ((0.5, 0.9, 0.1, 0.2, 1.0), (0.10, 0.40))
NOUN_PRIORS: dict[str, tuple[tuple[float, ...], tuple[float, float]]] = {
    **{n: _CUP for n in ("cup", "mug", "glass", "tumbler")},
    **{n: _CAN for n in ("can", "tin", "jar", "bottle", "cylinder")},
    **{n: _BIN for n in ("basket", "bin", "bowl", "tray", "container", "pot", "bucket", "crate")},
    **{n: _BOX for n in ("box", "carton", "package", "case")},
    **{n: _CUBE for n in ("cube", "block", "brick", "dice", "die")},
    **{n: _LONG for n in ("banana", "cutlery", "spoon", "fork", "knife", "pen", "marker", "stick", "cucumber")},
    **{n: _ROUND for n in ("lemon", "orange", "ball", "apple", "lime", "peach", "tomato", "sphere", "plum")},
    **{n: _PLATE for n in ("plate", "dish")},
}
# ref colour word -> {palette name: weight}; palette names are descriptors.COLOUR_NAMES.
_COLOUR_WEIGHTS: dict[str, dict[str, float]] = {
    "white": {"white": 1.0, "grey": 0.8}, "grey": {"grey": 1.0, "white": 0.6, "black": 0.4},
    "silver": {"grey": 1.0, "white": 0.8}, "black": {"black": 1.0, "grey": 0.5},
    "yellow": {"yellow": 1.0, "orange": 0.5}, "gold": {"yellow": 1.0, "orange": 0.8, "brown": 0.5},
    "golden": {"yellow": 1.0, "orange": 0.8, "brown": 0.5}, "orange": {"orange": 1.0, "red": 0.4, "yellow": 0.4},
    "red": {"red": 1.0, "pink": 0.4, "orange": 0.3}, "pink": {"pink": 1.0, "red": 0.5, "purple": 0.4},
    "magenta": {"pink": 1.0, "purple": 0.8}, "purple": {"purple": 1.0, "pink": 0.5, "blue": 0.3},
    "violet": {"purple": 1.0, "blue": 0.4}, "blue": {"blue": 1.0, "purple": 0.3}, "cyan": {"blue": 1.0, "green": 0.6},
    "green": {"green": 1.0}, "brown": {"brown": 1.0, "orange": 0.7, "red": 0.3},
    "beige": {"white": 0.8, "brown": 0.7, "orange": 0.6, "yellow": 0.5},
}
_WOODEN = {"brown": 1.0, "orange": 0.9, "yellow": 0.6, "red": 0.3}
_RELATIVE_WORDS = {"long": "aspect", "elongated": "aspect", "big": "size", "large": "size", "huge": "size",
                   "small": "-size", "little": "-size", "tiny": "-size", "tall": "height", "flat": "-height",
                   "short": "-height", "low": "-height"}
_MATERIAL_WORDS = {"wooden": _WOODEN, "wood": _WOODEN}


@dataclass(frozen=True)
class GroundingConfig:
    """Thresholds of :func:`ground_taskspec` (fractions, ratios; ``qualifier_scale`` metres)."""

    min_colour_fraction: float = 0.15
    colour_saturation: float = 0.5
    min_shape_prior: float = 0.1
    min_size_factor: float = 0.05
    size_softness: float = 0.35  # log-ratio scale outside a noun's size range
    ambiguity_ratio: float = 1.5
    qualifier_scale: float = 0.02
    qualifier_size_scale: float = 0.15  # on log(volume^(1/3))

    def __post_init__(self):
        if not self.ambiguity_ratio >= 1.0:
            raise ValueError(f"ambiguity_ratio must be >= 1, got {self.ambiguity_ratio}")
        if not (self.qualifier_scale > 0 and self.qualifier_size_scale > 0 and self.size_softness > 0):
            raise ValueError("qualifier_scale, qualifier_size_scale and size_softness must be positive")


@dataclass(frozen=True)
class GroundedObject:
    """One ref matched to a segment: ``role`` is ``manipulated`` or ``target``."""

    role: str
    index: int
    ref: ObjectRef
    segment: Segment
    score: float

    @property
    def key(self) -> str:
        """File-name key: ``manipulated_banana``, ``target0_box``."""
        label = "manipulated" if self.role == "manipulated" else f"target{self.index}"
        return f"{label}_{self.ref.name}"


@dataclass
class Grounding:
    manipulated: GroundedObject
    targets: tuple[GroundedObject, ...]
    scores: np.ndarray  # (refs, segments): manipulated first, then targets
    ignored_words: tuple[str, ...] = ()
    objects: tuple[GroundedObject, ...] = field(init=False)

    def __post_init__(self):
        self.objects = (self.manipulated, *self.targets)


def describe_segments(segments: list[Segment]) -> str:
    """One line per segment: colour, shape, extents (cm) and centre (m, world)."""
    lines = []
    for s in segments:
        d = s.descriptors
        e = " x ".join(f"{100 * v:.1f}" for v in d.extents)
        c = ", ".join(f"{v:+.3f}" for v in d.centre_W)
        lines.append(f"  segment {s.id}: {d.colour} {d.shape}, {e} cm, centre ({c}) m")
    return "\n".join(lines) if lines else "  (no segments)"


def _colour_factor(ref: ObjectRef, seg: Segment, cfg: GroundingConfig) -> float:
    weights = _COLOUR_WEIGHTS.get(ref.colour, {ref.colour: 1.0})
    hist = seg.descriptors.colour_histogram
    fraction = sum(w * hist.get(name, 0.0) for name, w in weights.items())
    return 0.0 if fraction < cfg.min_colour_fraction else min(1.0, fraction / cfg.colour_saturation)


def _absolute_factors(ref: ObjectRef, seg: Segment, cfg: GroundingConfig) -> float:
    d = seg.descriptors
    factor = _colour_factor(ref, seg, cfg) if ref.colour else 1.0
    prior = NOUN_PRIORS.get(ref.name)
    if prior is not None:
        shape = prior[0][_SHAPES.index(d.shape)]
        factor *= 0.0 if shape < cfg.min_shape_prior else shape
        lo, hi = prior[1]
        size = float(np.max(d.extents))
        outside = np.log(lo / size) if size < lo else np.log(size / hi) if size > hi else 0.0
        s = float(np.exp(-(outside / cfg.size_softness) ** 2))
        factor *= 0.0 if s < cfg.min_size_factor else s
    for word in ref.attributes:
        if word in _MATERIAL_WORDS:
            frac = sum(w * d.colour_histogram.get(n, 0.0) for n, w in _MATERIAL_WORDS[word].items())
            factor *= max(0.1, min(1.0, frac / cfg.colour_saturation))
    return factor


def _measure(kind: str, seg: Segment) -> float:
    e = seg.descriptors.extents
    if kind == "aspect":
        return float(e[0] / max(e[1], 1e-6))
    if kind == "size":
        return float(np.prod(e)) ** (1 / 3)
    return float(e[2])  # height


def _relative_factors(ref: ObjectRef, segs: list[Segment], ok: np.ndarray, X_CW: np.ndarray | None,
                      cfg: GroundingConfig) -> np.ndarray:
    out = np.ones(len(segs))
    cand = np.flatnonzero(ok)
    if len(cand) == 0:
        return out
    for word in ref.attributes:
        kind = _RELATIVE_WORDS.get(word)
        if kind is None:
            continue
        sign, kind = (-1.0, kind[1:]) if kind.startswith("-") else (1.0, kind)
        v = np.array([_measure(kind, segs[i]) for i in cand])
        ratio = v / v.max() if sign > 0 else v.min() / np.maximum(v, 1e-9)
        out[cand] *= ratio ** 2
    if ref.qualifier is not None:
        centres = np.array([segs[i].descriptors.centre_W for i in cand])
        p_C = centres if X_CW is None else centres @ X_CW[:3, :3].T + X_CW[:3, 3]
        q, scale = ref.qualifier, cfg.qualifier_scale
        if q in ("left", "right"):
            v = p_C[:, 0] * (1.0 if q == "right" else -1.0)
        elif q in ("front", "back"):
            v = p_C[:, 2] * (1.0 if q == "back" else -1.0)
        elif q == "middle":
            v = -np.abs(p_C[:, 0] - np.median(p_C[:, 0]))
        elif q in ("nearest", "farthest"):
            v = np.hypot(centres[:, 0], centres[:, 1]) * (1.0 if q == "farthest" else -1.0)
        else:  # biggest / smallest
            size = np.log([_measure("size", segs[i]) for i in cand])
            v, scale = size * (1.0 if q == "biggest" else -1.0), cfg.qualifier_size_scale
        out[cand] *= np.exp(-(v.max() - v) / scale)
    return out


def score_refs(refs: list[ObjectRef], segments: list[Segment], *, X_WC: np.ndarray | None = None,
               config: GroundingConfig | None = None) -> np.ndarray:
    """Score matrix ``(len(refs), len(segments))`` in [0, 1]; 0 = incompatible."""
    cfg = config or GroundingConfig()
    missing = [s.id for s in segments if s.descriptors is None]
    if missing:
        raise GroundingError(f"segments {missing} have no descriptors; segment with describe=True")
    X_CW = None if X_WC is None else np.linalg.inv(np.asarray(X_WC, dtype=float))
    scores = np.zeros((len(refs), len(segments)))
    for r, ref in enumerate(refs):
        absolute = np.array([_absolute_factors(ref, s, cfg) for s in segments])
        scores[r] = absolute * _relative_factors(ref, segments, absolute > 0, X_CW, cfg)
    return scores


def _assign(log_scores: np.ndarray) -> tuple[np.ndarray, float] | None:
    """Best assignment (segment per ref) and its total log-score; None if infeasible."""
    from scipy.optimize import linear_sum_assignment

    finite = np.isfinite(log_scores)
    cost = np.where(finite, -log_scores, 1e6)
    rows, cols = linear_sum_assignment(cost)
    if len(rows) < log_scores.shape[0] or not finite[rows, cols].all():
        return None
    return cols[np.argsort(rows)], float(log_scores[rows, cols].sum())


def ground_taskspec(spec: TaskSpec, segments: list[Segment], *, X_WC: np.ndarray | None = None,
                    config: GroundingConfig | None = None) -> Grounding:
    """Ground ``spec``'s manipulated object and targets in ``segments`` (see the module
    docstring). ``X_WC``: the base camera pose, for left/right/front/back qualifiers.
    Raises :class:`GroundingError` (absent or ambiguous) listing what was seen."""
    cfg = config or GroundingConfig()
    refs = [spec.manipulated, *spec.targets]
    roles = [("manipulated", 0)] + [("target", i) for i in range(len(spec.targets))]
    seen = describe_segments(segments)
    scores = score_refs(refs, segments, X_WC=X_WC, config=cfg)
    with np.errstate(divide="ignore"):
        log_scores = np.log(scores)
    # groups: identical target refs of one counted phrase are interchangeable
    group_of = list(range(len(refs)))
    for r in range(1, len(refs)):
        for q in range(1, r):
            if refs[q] == refs[r] and refs[r].count > 1:
                group_of[r] = group_of[q]
                break
    for r, ref in enumerate(refs):
        members = [m for m in range(len(refs)) if group_of[m] == group_of[r]]
        compatible = int(np.count_nonzero(scores[r] > 0))
        if compatible < len(members):
            need = f"{len(members)} of '{ref.phrase or ref.describe()}'" if len(members) > 1 else f"'{ref.phrase or ref.describe()}'"
            raise GroundingError(f"no segment matches {need} ({ref.describe()}): {compatible} compatible segment(s) "
                                 f"for colour/shape/size. Seen:\n{seen}")
    best = _assign(log_scores)
    if best is None:
        raise GroundingError(f"the objects {[r.describe() for r in refs]} cannot all be matched to different "
                             f"segments (too few compatible segments). Seen:\n{seen}")
    cols, total = best
    for g in sorted(set(group_of)):
        members = [m for m in range(len(refs)) if group_of[m] == g]
        for m in members:
            forbidden = log_scores.copy()
            forbidden[members, cols[m]] = -np.inf
            alt = _assign(forbidden)
            if alt is not None and total - alt[1] < np.log(cfg.ambiguity_ratio):
                other = [int(c) for c in alt[0][members] if c not in cols[members]]
                ref = refs[m]
                raise GroundingError(
                    f"'{ref.phrase or ref.describe()}' is ambiguous: segment {segments[cols[m]].id} and segment "
                    f"{segments[other[0]].id if other else '?'} fit nearly equally well (score ratio "
                    f"{np.exp(total - alt[1]):.2f} < {cfg.ambiguity_ratio}); add a colour or a qualifier "
                    f"(left, right, front, back, biggest ...). Seen:\n{seen}")
    ignored = tuple(sorted({w for ref in refs for w in ref.attributes
                            if w not in _RELATIVE_WORDS and w not in _MATERIAL_WORDS}))
    if ignored:
        log.info("grounding ignored the words %s (no descriptor for them)", list(ignored))
    grounded = [GroundedObject(role, i, refs[r], segments[int(cols[r])], float(scores[r, cols[r]]))
                for r, (role, i) in enumerate(roles)]
    return Grounding(manipulated=grounded[0], targets=tuple(grounded[1:]), scores=scores, ignored_words=ignored)
