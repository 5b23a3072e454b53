"""The report figures: which plan, a legend, readable with many photos, titled."""

from __future__ import annotations

import numpy as np
import pytest

from flyplan.reports.figures import (MAX_ARROWS, coverage_figure, coverage_png,
                                     robustness_figure, robustness_png)
from mission.site import load_site
from planner.robustness import robustness
from tests.helpers import small_site


@pytest.fixture(scope="module")
def bundle(tmp_path_factory):
    return load_site(small_site(tmp_path_factory.mktemp("site")))


def _views(n: int) -> np.ndarray:
    rng = np.random.default_rng(0)
    return np.column_stack([rng.uniform(-50, 50, (n, 2)), np.full(n, 1500.0),
                            rng.uniform(0, 360, n), rng.uniform(-90, -30, n)])


def test_coverage_map_names_the_plan_and_explains_its_marks(bundle):
    import matplotlib.pyplot as plt
    views = _views(12)
    fig = coverage_figure(bundle, views, bundle.site.scorer().score(views), "grid")
    ax = fig.axes[0]
    assert "plan grid" in ax.get_title() and bundle.site.name in ax.get_title()
    labels = [t.get_text() for t in ax.get_legend().get_texts()]
    assert {"reconstructable", "unseen", "camera (12)"} <= set(labels)
    assert any(label.startswith("view direction") for label in labels)
    plt.close(fig)


def test_coverage_map_of_1200_photos_draws_a_sample_of_the_arrows(bundle):
    import matplotlib.pyplot as plt
    from matplotlib.quiver import Quiver
    views = _views(1200)
    fig = coverage_figure(bundle, views, bundle.site.scorer().score(views), "optimized")
    quiver = [c for c in fig.axes[0].collections if isinstance(c, Quiver)][0]
    assert len(quiver.U) == MAX_ARROWS
    labels = [t.get_text() for t in fig.axes[0].get_legend().get_texts()]
    assert f"view direction (horizontal part), {MAX_ARROWS} of 1200 shown" in labels
    plt.close(fig)
    png = coverage_png(bundle, views, bundle.site.scorer().score(views), "optimized")
    assert png.startswith(b"\x89PNG")


def test_robustness_figure_has_a_title(bundle):
    import matplotlib.pyplot as plt
    levels = robustness(bundle.site.scorer(), _views(8), seed=1)
    fig = robustness_figure(levels, "case 1", "optimized")
    assert fig.axes[0].get_title() == "case 1, plan optimized: robustness to pose error"
    plt.close(fig)
    assert robustness_png(levels, "case 1", "optimized").startswith(b"\x89PNG")
