"""experiments/reproduce.py: the paper's figures from a quick sweep (``pytest -m slow``)."""

from __future__ import annotations

import numpy as np
import pytest


@pytest.mark.slow
def test_reproduce_quick_makes_every_figure(tmp_path):
    from ftcbf_mj.experiments.reproduce import reproduce

    rep = reproduce(tmp_path, quick=True, engines="ideal", progress=False, log=lambda s: None)
    import matplotlib.image as mpimg

    for f in rep["figures"]:
        img = mpimg.imread(tmp_path / f)  # a real PNG with drawn content, not a blank canvas
        assert img.shape[0] > 200 and img.shape[1] > 200, f
        colours = np.unique((img[..., :3] * 255).astype(np.uint8).reshape(-1, 3), axis=0)
        assert len(colours) > 20, (f, len(colours))
    assert set(rep["series"]) == {"default/ideal", "paper/ideal"}  # both presets
    g = rep["series"]["default/ideal"]["all_runs"]
    assert g["below_ds"] == 0 and g["collisions"] == 0 and g["input_limit_violations"] == 0
