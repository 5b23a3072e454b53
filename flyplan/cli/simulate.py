"""``fly-plan simulate``."""

from __future__ import annotations

import json
from pathlib import Path

import click

from flyplan.cli.options import json_option, site_argument
from flyplan.cli.progress import ConsoleProgress

DENSE_CHOICES = ("sgbm", "openmvs", "both", "none")


@click.command()
@site_argument()
@click.option("--out", "out_dir", metavar="DIR", required=True, type=click.Path(file_okay=False),
              help="The site's output folder: plan.json is read from (or planned into) it; "
                   "results go to DIR/sim/.")
@click.option("--plans", metavar="NAMES", default=None,
              help="Comma-separated plans of DIR/plan.json to simulate (grid, noisy_grid, "
                   "arc, double_grid, five_way, optimized, ...); default: all of them.")
@click.option("--flight", "flight_dir", metavar="DIR", type=click.Path(file_okay=False),
              help="Simulate a flight's executed poses (DIR/flight) instead of plans; its "
                   "rendered photos (--render-photos) are used when present.")
@click.option("--fast", is_flag=True, help="Triangulate from the true poses instead of "
                                           "incremental mapping.")
@click.option("--scale", type=click.FloatRange(0.02, 1.0), default=0.25, show_default=True,
              help="Rendered pixels per side, as a fraction of the camera's.")
@click.option("--detail-m", type=click.FloatRange(min=0), default=None,
              help="Std of the fractal relief added to the truth (default: one rendered GSD).")
@click.option("--tolerance-m", type=click.FloatRange(min=0, min_open=True), default=None,
              help="Completeness radius (default: five rendered GSDs).")
@click.option("--gps-noise-m", type=click.FloatRange(min=0), default=0.5, show_default=True,
              help="Horizontal GPS error of the plans' photo tags (vertical 1.5x).")
@click.option("--seed", type=int, default=1, show_default=True,
              help="Seed of the truth's relief and albedo, the GPS error and the sensor "
                   "noise.")
@click.option("--dense", type=click.Choice(DENSE_CHOICES), default="sgbm", show_default=True,
              help="After the sparse cloud, a dense one: sgbm (OpenCV semi-global matching "
                   "on pairs rectified from the sparse model's poses, fused by depth "
                   "consistency), openmvs (OpenMVS PatchMatch at half size, from "
                   "../shared/tools/openmvs), both (each in Table 11), none.")
@click.option("--no-dense", is_flag=True, help="The same as --dense none.")
@json_option("report.json")
def simulate(site_file, out_dir, plans, flight_dir, fast, scale, detail_m, tolerance_m,
             gps_noise_m, seed, dense, no_dense, as_json) -> None:
    """Render every photo of each plan (or of a flight), rebuild the site with COLMAP and
    measure accuracy and completeness against the truth (the paper's Table 11)."""
    from flyplan.actions.simulate import simulate_command
    from reconstruction.options import SimOptions
    from reconstruction.pipeline import clean_json

    engines = () if no_dense or dense == "none" else (
        ("sgbm", "openmvs") if dense == "both" else (dense,))
    opts = SimOptions(scale=scale, detail_m=detail_m, tolerance_m=tolerance_m,
                      gps_noise_m=gps_noise_m, fast=fast, seed=seed, dense=bool(engines),
                      engines=engines or ("sgbm",))
    with ConsoleProgress(as_json, transient=False) as bar:
        tasks: dict[tuple[str, str], int] = {}

        def stage(plan, name, k, n):
            key = (plan, name)
            if key not in tasks:
                for t in tasks.values():  # the previous stage is done
                    bar.finish(t)
                tasks[key] = bar.task(f"{plan}: {name}", total=n or None)
            bar.update(tasks[key], completed=k, total=n or None, info=f"{k}/{n}" if n else "")
        report = simulate_command(site_file, out_dir, plans, flight_dir, opts, stage)
    if as_json:
        click.echo(json.dumps(clean_json(report), indent=2))
        return
    click.echo((Path(out_dir) / "sim" / "report.md").read_text())
