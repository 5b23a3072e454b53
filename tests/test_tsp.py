"""TSP: exact on TSPLIB (<= 100 nodes) against the documented optima, heuristic quality."""

import subprocess
import sys

import numpy as np
import pytest

from flyplan.actions.tsp import best_known, read_tour, read_tsplib, solve_tsplib
from planner.errors import TsplibError
from planner.tsplib import tsplib_distances
from planner.tsp import euclidean_matrix, heuristic_tour, solve_tsp, tour_length
from tests.helpers import REPO, SHARED_DATA, shared

TSP_DIR = SHARED_DATA / "tsp"
SMALL = sorted(p.stem for p in TSP_DIR.glob("*.tsp")
               if int(next(l for l in p.read_text().splitlines()
                           if l.startswith("DIMENSION")).split(":")[1]) <= 100) \
    if TSP_DIR.is_dir() else []


@pytest.mark.parametrize("name", SMALL or ["(no shared data)"])
def test_tsplib_optimum_proven(name):
    d = shared("tsp")
    best = best_known(d / "bestSolutions.txt")
    r = solve_tsplib(d / f"{name}.tsp", time_limit_s=120)
    assert r["optimal"] and r["length"] == best[name]
    assert r["lower_bound"] == pytest.approx(best[name])
    assert sorted(r["tour"]) == list(range(1, r["n"] + 1))


def test_distance_rules_reproduce_official_tours():
    d = shared("tsp")
    best = best_known(d / "bestSolutions.txt")
    for tour_file in sorted(d.glob("*.opt.tour")):
        name = tour_file.name.split(".")[0]
        inst = read_tsplib(d / f"{name}.tsp")
        assert tour_length(inst.distance_matrix(), read_tour(tour_file)) == best[name], name


@pytest.mark.parametrize("seed", range(6))
def test_heuristic_within_5_percent_of_optimum(seed):
    rng = np.random.default_rng(seed)
    pts = rng.uniform(0, 1000, (60, 3))
    d = euclidean_matrix(pts)
    exact = solve_tsp(d, time_limit_s=120)
    assert exact.optimal
    h = heuristic_tour(d, seed=seed)
    assert sorted(h) == list(range(60)) and h[0] == 0
    assert tour_length(d, h) <= 1.05 * exact.length_m
    assert tour_length(d, exact.order) == pytest.approx(exact.length_m)


def test_tour_visits_every_node_once_from_start():
    rng = np.random.default_rng(1)
    d = euclidean_matrix(rng.uniform(0, 100, (25, 2)))
    for start in (0, 7):
        t = solve_tsp(d, start=start)
        assert t.order[0] == start and sorted(t.order) == list(range(25))


def test_fallback_above_size_limit_reports_gap():
    rng = np.random.default_rng(2)
    d = euclidean_matrix(rng.uniform(0, 100, (40, 2)))
    t = solve_tsp(d, exact_max_nodes=20)
    assert not t.optimal and t.method == "heuristic"
    assert 0 < t.lower_bound <= t.length_m and 0 <= t.gap < 0.2


def test_tiny_and_bad_matrices():
    assert solve_tsp(np.zeros((1, 1))).length_m == 0.0
    assert solve_tsp(euclidean_matrix(np.array([[0, 0], [3, 4]]))).length_m == 10.0
    from planner.errors import PlanError
    with pytest.raises(PlanError):
        solve_tsp(np.array([[0, 1], [2, 0]]))


def test_geo_and_att_rules():
    c = np.array([[38.24, 20.42], [39.57, 26.15]])  # ulysses16 nodes 1, 2
    assert tsplib_distances(c, "GEO")[0, 1] == 509
    a = tsplib_distances(np.array([[0, 0], [10, 0]]), "ATT")
    assert a[0, 1] == 4  # sqrt(10) = 3.16 -> nint 3 < r -> 4


BAD = [
    ("NAME: x\nTYPE: ATSP\nDIMENSION: 2\nEDGE_WEIGHT_TYPE: EUC_2D\nNODE_COORD_SECTION\n"
     "1 0 0\n2 1 1\nEOF\n", "only symmetric TSP"),
    ("NAME: x\nTYPE: TSP\nDIMENSION: 3\nEDGE_WEIGHT_TYPE: EUC_2D\nNODE_COORD_SECTION\n"
     "1 0 0\n2 1 1\nEOF\n", "DIMENSION = 3 but 2 nodes"),
    ("NAME: x\nTYPE: TSP\nDIMENSION: 2\nEDGE_WEIGHT_TYPE: MAN_3D\nNODE_COORD_SECTION\n"
     "1 0 0\n2 1 1\nEOF\n", "EDGE_WEIGHT_TYPE = 'MAN_3D'"),
    ("NAME: x\nTYPE: TSP\nDIMENSION: 2\nEDGE_WEIGHT_TYPE: EUC_2D\nNODE_COORD_SECTION\n"
     "1 0 zero\n2 1 1\nEOF\n", "bad node line"),
    ("NAME: x\nTYPE: TSP\nDIMENSION: 2\nEDGE_WEIGHT_TYPE: EXPLICIT\nEDGE_WEIGHT_SECTION\n"
     "0 1\n1 0\nEOF\n", "EDGE_WEIGHT_SECTION is not supported"),
]


@pytest.mark.parametrize("text,needle", BAD)
def test_bad_tsplib_files(tmp_path, text, needle):
    f = tmp_path / "bad.tsp"
    f.write_text(text)
    with pytest.raises(TsplibError, match=needle):
        read_tsplib(f)
    r = subprocess.run([sys.executable, "-m", "flyplan", "tsp", str(f)], capture_output=True,
                       text=True, cwd=REPO)
    assert r.returncode == 2 and needle.split("=")[0].strip() in r.stderr
    assert "Traceback" not in r.stderr


def test_tsp_cli_json():
    f = shared("tsp", "ulysses16.tsp")
    r = subprocess.run([sys.executable, "-m", "flyplan", "tsp", str(f), "--json"],
                       capture_output=True, text=True, cwd=REPO)
    import json
    doc = json.loads(r.stdout)  # nothing but JSON on stdout (HiGHS' banner silenced)
    assert {"name", "n", "length", "optimal", "lower_bound", "seconds"} <= set(doc)
    assert doc["optimal"] and doc["length"] == 6859


# --- large tours ------------------------------------------------------------------------

from hypothesis import given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

from planner.tsp import _nearest_neighbour, fast_tour, one_tree_bound  # noqa: E402


@settings(max_examples=40, deadline=None)
@given(st.integers(4, 300), st.integers(0, 10_000), st.booleans())
def test_heuristic_tour_is_a_permutation_no_longer_than_nearest_neighbour(n, seed, lattice):
    rng = np.random.default_rng(seed)
    if lattice:  # survey grids: many equal distances
        k = int(np.ceil(np.sqrt(n)))
        pts = np.stack(np.meshgrid(np.arange(k), np.arange(k)), -1).reshape(-1, 2)[:n] * 10.0
    else:
        pts = rng.uniform(0, 1000, (n, 3))
    d = euclidean_matrix(pts)
    start = int(rng.integers(0, n))
    t = fast_tour(d, start, time_limit_s=0.2, seed=seed)
    assert t[0] == start and sorted(t) == list(range(n))
    assert tour_length(d, t) <= tour_length(d, _nearest_neighbour(d, start)) + 1e-6


def test_large_plan_gets_the_heuristic_with_a_valid_bound():
    rng = np.random.default_rng(4)
    d = euclidean_matrix(rng.uniform(0, 1000, (600, 2)))
    t = solve_tsp(d, time_limit_s=3.0)
    assert t.method == "heuristic" and sorted(t.order) == list(range(600))
    assert 0 < t.lower_bound <= t.length_m
    # Random uniform points: the tour is within a few percent of the optimum, so a bound
    # within 10 % of it means both are good.
    assert t.gap < 0.10
    # Without time the bound is still valid (half the two shortest edges per node).
    b = one_tree_bound(d, t.length_m, deadline_s=0.0)
    assert 0 < b <= t.lower_bound + 1e-9


def test_blossom_cuts_prove_an_odd_lattice_tour_optimal():
    # A 7 x 7 survey grid and a home on the ground: the subtour LP leaves a gap there
    # (odd lattices need one diagonal) that only 2-matching (blossom) cuts close.
    p = np.stack(np.meshgrid(np.arange(7) * 10.0, np.arange(7) * 6.0), -1).reshape(-1, 2)
    p = np.vstack([[-15.0, -10.0, 0.0], np.column_stack([p, np.full(49, 40.0)])])
    t = solve_tsp(euclidean_matrix(p), time_limit_s=120)
    assert t.optimal and t.method == "branch-and-cut"
