"""Entry point of ``drake-twin twin`` (dispatched from ``drake_twin.cli``): argument
handling only; the work is in :mod:`drake_twin.twin.builder` and :mod:`.batch`."""

from __future__ import annotations

import json
import logging

import numpy as np

log = logging.getLogger(__name__)

__all__ = ["twin"]


def twin(args) -> int:
    from drake_twin.config import load_config
    from drake_twin.episode import load_episode
    from drake_twin.twin.batch import MaskedObject, build_twins, read_mask
    from drake_twin.twin.builder import TwinConfig, TwinError

    if (args.mask is None) == (args.perception is None):
        raise TwinError("give either --mask M.png (with --label) or --perception DIR, not both or neither")
    if args.mask is not None and not args.label:
        raise TwinError("--mask needs --label (the object's words, e.g. 'yellow cube')")
    config = load_config(TwinConfig, args.config)
    episode = load_episode(args.episode)
    if args.mask is not None:
        name = args.label.strip().replace(" ", "_")
        objects = [MaskedObject(name, args.label, args.role, read_mask(args.mask))]
    else:
        objects = args.perception
    twins = build_twins(episode, objects, config, rng=np.random.default_rng(args.seed), out_dir=args.out)
    for t in twins.values():
        print(json.dumps({"name": t.name, "sdf": str(t.sdf_path), "mass": round(t.mass, 4), "material": t.material,
                          "source": f"{t.source}/{t.kind}", "xyz": [round(float(v), 4) for v in t.X_WO[:3, 3]]}))
    return 0
