"""The figures of the reports: coverage maps (the paper's Fig. 9) and robustness curves
(Fig. 10), as PNG bytes for the atomic writers."""

from __future__ import annotations

import numpy as np

from mission.site import SiteBundle
from reconstruction.maps import figure_png

# Cell colours: reconstructable, visible only, unseen.
RECONSTRUCTABLE_RGB = (0.1, 0.65, 0.2)
VISIBLE_RGB = (0.85, 0.15, 0.1)
UNSEEN_RGB = (0.45, 0.45, 0.45)
CAMERA_COLOUR = "navy"
# Above this many photos the map draws every camera smaller and thinner, and only a
# sample of the view arrows, so that the terrain stays visible.
DENSE_PHOTOS = 200
MAX_ARROWS = 400


def _hillshade_rgb(terrain) -> tuple[np.ndarray, np.ndarray]:
    """A light grey hillshade (ny, nx, 3) of the planning grid, and the shade (ny, nx)."""
    dzdy, dzdx = np.gradient(terrain.height_m, terrain.resolution_m)
    shade = np.clip(0.55 + 0.45 * (-dzdx * 0.5 + dzdy * 0.5) / np.sqrt(1 + dzdx**2 + dzdy**2),
                    0, 1)
    return np.repeat(shade[..., None], 3, axis=2) * 0.35 + 0.6, shade


def _draw_cameras(ax, views: np.ndarray, extent_m: float) -> None:
    """Cameras as triangles, view directions as arrows whose length is the horizontal
    part of the optical axis (a nadir photo: no arrow); thinned out for dense plans."""
    n = len(views)
    dense = n > DENSE_PHOTOS
    arrows = views
    if n > MAX_ARROWS:  # an even sample of the tour keeps the pattern readable
        arrows = views[np.linspace(0, n - 1, MAX_ARROWS).astype(int)]
    az, el = np.radians(arrows[:, 3]), np.radians(arrows[:, 4])
    length = (0.06 if dense else 0.12) * extent_m
    ax.quiver(arrows[:, 0], arrows[:, 1], np.sin(az) * np.cos(el) * length,
              np.cos(az) * np.cos(el) * length, angles="xy", scale_units="xy", scale=1,
              width=0.0015 if dense else 0.003, color=CAMERA_COLOUR, alpha=0.6 if dense else 1.0)
    ax.plot(views[:, 0], views[:, 1], "^", color=CAMERA_COLOUR, ms=2 if dense else 4,
            alpha=0.6 if dense else 1.0, linestyle="none")


def _coverage_legend(ax, n_views: int, n_arrows: int) -> None:
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch
    arrows = "view direction (horizontal part)" + (
        f", {n_arrows} of {n_views} shown" if n_arrows < n_views else "")
    handles = [Patch(color=RECONSTRUCTABLE_RGB, label="reconstructable"),
               Patch(color=VISIBLE_RGB, label="viewable, not reconstructable"),
               Patch(color=UNSEEN_RGB, label="unseen"),
               Line2D([], [], marker="^", color=CAMERA_COLOUR, linestyle="none",
                      label=f"camera ({n_views})"),
               Line2D([], [], marker=r"$\rightarrow$", color=CAMERA_COLOUR, linestyle="none",
                      markersize=12, label=arrows)]
    ax.legend(handles=handles, loc="upper center", bbox_to_anchor=(0.5, -0.09), ncol=3,
              fontsize=8, frameon=False)


def coverage_png(bundle: SiteBundle, views: np.ndarray, score, plan_name: str) -> bytes:
    """Fig. 9 for the plan ``plan_name`` as PNG bytes (see :func:`coverage_figure`)."""
    import matplotlib.pyplot as plt
    fig = coverage_figure(bundle, views, score, plan_name)
    data = figure_png(fig)
    plt.close(fig)
    return data


def coverage_figure(bundle: SiteBundle, views: np.ndarray, score, plan_name: str):
    """Fig. 9 for the plan ``plan_name``: reconstructable green, visible-only red, unseen
    grey, over a hillshade; cameras as triangles with their view directions."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t = bundle.site.terrain
    rgb, shade = _hillshade_rgb(t)
    palette = np.array([RECONSTRUCTABLE_RGB, VISIBLE_RGB, UNSEEN_RGB])
    colour = np.where(score.functional, 0, np.where(score.seen, 1, 2))
    jj, ii = t.point_cell[:, 0], t.point_cell[:, 1]
    rgb[jj, ii] = palette[colour] * (0.75 + 0.25 * shade[jj, ii, None])
    x0, y0, x1, y1 = t.extent_m
    r = t.resolution_m / 2
    aspect = (y1 - y0) / max(x1 - x0, 1e-9)
    fig, ax = plt.subplots(figsize=(8, max(3.0, 8 * aspect) + 1.6))
    ax.imshow(rgb, origin="lower", extent=(x0 - r, x1 + r, y0 - r, y1 + r),
              interpolation="nearest")
    _draw_cameras(ax, views, max(x1 - x0, y1 - y0))
    ax.set_xlim(x0 - r, x1 + r)
    ax.set_ylim(y0 - r, y1 + r)
    ax.set_xlabel("east (m)")
    ax.set_ylabel("north (m)")
    ax.set_title(f"{bundle.site.name}, plan {plan_name} ({len(views)} photos): "
                 f"{100 * score.functional_coverage:.2f} % reconstructable, "
                 f"{100 * score.coverage:.2f} % viewable", fontsize=10)
    _coverage_legend(ax, len(views), min(len(views), MAX_ARROWS))
    return fig


def robustness_png(levels, site_name: str, plan_name: str) -> bytes:
    """Fig. 10 as PNG bytes (see :func:`robustness_figure`)."""
    import matplotlib.pyplot as plt
    fig = robustness_figure(levels, site_name, plan_name)
    data = figure_png(fig)
    plt.close(fig)
    return data


def robustness_figure(levels, site_name: str, plan_name: str):
    """Fig. 10: percent reconstructable of ``plan_name`` against +-k m / +-k deg noise."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    k = np.array([r.noise_m for r in levels])
    mean = np.array([r.functional_coverage_mean for r in levels]) * 100
    p5 = np.array([r.p5 for r in levels]) * 100
    p95 = np.array([r.p95 for r in levels]) * 100
    fig, ax = plt.subplots(figsize=(6, 4))
    ax.fill_between(k, p5, p95, alpha=0.3, label="5-95 %")
    ax.plot(k, mean, "o-", label="mean")
    ax.set_xlabel("noise: +-k m and +-k deg")
    ax.set_ylabel("percent reconstructable")
    ax.set_title(f"{site_name}, plan {plan_name}: robustness to pose error", fontsize=10)
    ax.legend()
    ax.grid(alpha=0.3)
    return fig


def measured_robustness_png(levels_by_plan: dict, site_name: str) -> bytes:
    """Fig. 10 under the measured execution error: percent reconstructable of each plan
    against the scale of the measured error (1 = as flown), mean and 10th percentile."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 4))
    for name, levels in levels_by_plan.items():
        k = np.array([lv.scale for lv in levels])
        mean = np.array([lv.functional_coverage_mean for lv in levels]) * 100
        p10 = np.array([lv.p10 for lv in levels]) * 100
        line, = ax.plot(k, mean, "o-", label=f"{name}: mean")
        ax.plot(k, p10, "--", color=line.get_color(), label=f"{name}: 10th percentile")
    ax.axvline(1.0, color="grey", lw=0.8)
    ax.set_xlabel("execution error, multiple of the measured (1 = as flown)")
    ax.set_ylabel("percent reconstructable")
    ax.set_title(f"{site_name}: robustness to the measured pose error", fontsize=10)
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    data = figure_png(fig)
    plt.close(fig)
    return data
