"""TSPLIB instances (symmetric TSP, NODE_COORD_SECTION) with TSPLIB's own distance rules.

EUC_2D: nint(sqrt(dx^2 + dy^2)). ATT: pseudo-Euclidean, r = sqrt((dx^2 + dy^2) / 10),
t = nint(r), d = t + 1 if t < r else t. GEO: coordinates are DDD.MM (degrees and
minutes); lat/lon = PI * (deg + 5 * min / 3) / 180 with deg the integer part and
PI = 3.141592; d = int(RRR * acos(0.5 ((1 + q1) q2 - (1 - q1) q3)) + 1), RRR = 6378.388.
(Reinelt, TSPLIB 95 documentation.)
"""

from __future__ import annotations

from dataclasses import dataclass
import numpy as np

from planner.errors import TsplibError

SUPPORTED = ("EUC_2D", "ATT", "GEO", "CEIL_2D")
GEO_PI = 3.141592  # TSPLIB's own truncated pi: the optima are computed with it
GEO_EARTH_RADIUS_KM = 6378.388


@dataclass(frozen=True, eq=False)
class TsplibInstance:
    """A symmetric TSP: its name, TSPLIB distance rule and node coordinates (n, 2)."""

    name: str
    edge_weight_type: str
    coords: np.ndarray  # (n, 2)

    @property
    def n(self) -> int:
        return len(self.coords)

    def distance_matrix(self) -> np.ndarray:
        return tsplib_distances(self.coords, self.edge_weight_type)


def nint(x):
    """TSPLIB's nearest integer (halves round up)."""
    return np.floor(np.asarray(x) + 0.5)


def tsplib_distances(coords: np.ndarray, kind: str) -> np.ndarray:
    """(n, n) integer-valued distances under TSPLIB's rule ``kind``."""
    c = np.asarray(coords, float)
    dx = c[:, None, 0] - c[None, :, 0]
    dy = c[:, None, 1] - c[None, :, 1]
    if kind == "EUC_2D":
        d = nint(np.sqrt(dx * dx + dy * dy))
    elif kind == "CEIL_2D":
        d = np.ceil(np.sqrt(dx * dx + dy * dy))
    elif kind == "ATT":
        r = np.sqrt((dx * dx + dy * dy) / 10.0)
        t = nint(r)
        d = np.where(t < r, t + 1, t)
    elif kind == "GEO":
        deg = np.trunc(c)
        rad = GEO_PI * (deg + 5.0 * (c - deg) / 3.0) / 180.0
        lat, lon = rad[:, 0], rad[:, 1]
        q1 = np.cos(lon[:, None] - lon[None, :])
        q2 = np.cos(lat[:, None] - lat[None, :])
        q3 = np.cos(lat[:, None] + lat[None, :])
        arg = np.clip(0.5 * ((1.0 + q1) * q2 - (1.0 - q1) * q3), -1.0, 1.0)
        d = np.trunc(GEO_EARTH_RADIUS_KM * np.arccos(arg) + 1.0)
    else:
        raise TsplibError(f"EDGE_WEIGHT_TYPE {kind!r} is not supported; supported: "
                          f"{', '.join(SUPPORTED)}")
    np.fill_diagonal(d, 0.0)
    return d


def parse_tsplib(text: str, where: str, default_name: str = "") -> TsplibInstance:
    """Parse the text of a TSPLIB .tsp file (``where`` names it in errors); one-line
    :class:`TsplibError` on anything malformed."""
    path = where
    lines = text.splitlines()
    header: dict[str, str] = {}
    coords: list[tuple[int, float, float]] = []
    section = None
    for lineno, raw in enumerate(lines, 1):
        line = raw.strip()
        if not line:
            continue
        if line == "EOF":
            break
        if section == "NODE_COORD_SECTION":
            parts = line.split()
            if parts[0].isalpha() or ":" in line:
                section = None
            else:
                try:
                    coords.append((int(parts[0]), float(parts[1]), float(parts[2])))
                except (ValueError, IndexError):
                    raise TsplibError(f"{path}:{lineno}: bad node line {line!r}: expected "
                                      f"'index x y'") from None
                continue
        if line.endswith("_SECTION") or line in ("NODE_COORD_SECTION",):
            section = line
            if line not in ("NODE_COORD_SECTION", "DISPLAY_DATA_SECTION"):
                raise TsplibError(f"{path}:{lineno}: {line} is not supported (only "
                                  f"NODE_COORD_SECTION instances)")
            continue
        if section == "DISPLAY_DATA_SECTION":
            continue
        if ":" in line:
            k, v = line.split(":", 1)
            header[k.strip().upper()] = v.strip()
        else:
            raise TsplibError(f"{path}:{lineno}: unexpected line {line!r}")
    kind = header.get("TYPE", "TSP").split()[0]
    if kind != "TSP":
        raise TsplibError(f"{path}: TYPE = {kind!r}: only symmetric TSP instances are supported")
    ewt = header.get("EDGE_WEIGHT_TYPE")
    if ewt not in SUPPORTED:
        raise TsplibError(f"{path}: EDGE_WEIGHT_TYPE = {ewt!r}: supported: {', '.join(SUPPORTED)}")
    if not coords:
        raise TsplibError(f"{path}: no NODE_COORD_SECTION with nodes")
    dim = header.get("DIMENSION")
    if dim is None or not dim.isdigit():
        raise TsplibError(f"{path}: DIMENSION = {dim!r}: must be a positive integer")
    if int(dim) != len(coords):
        raise TsplibError(f"{path}: DIMENSION = {dim} but {len(coords)} nodes are listed")
    ids = [c[0] for c in coords]
    if sorted(ids) != list(range(1, len(ids) + 1)):
        raise TsplibError(f"{path}: node indices must be 1..{len(ids)} once each")
    coords.sort()
    arr = np.array([[c[1], c[2]] for c in coords])
    if not np.all(np.isfinite(arr)):
        raise TsplibError(f"{path}: non-finite coordinates")
    return TsplibInstance(header.get("NAME", default_name), ewt, arr)


def parse_tour(text: str) -> np.ndarray:
    """0-based node order of the text of a TSPLIB .tour file."""
    out, on = [], False
    for line in text.splitlines():
        s = line.strip()
        if s == "TOUR_SECTION":
            on = True
            continue
        if on:
            for tok in s.split():
                v = int(tok)
                if v == -1:
                    return np.array(out) - 1
                out.append(v)
    return np.array(out) - 1


def parse_best_known(text: str) -> dict[str, int]:
    """Optima of the text of bestSolutions.txt (``name : value`` lines)."""
    out = {}
    for line in text.splitlines():
        if ":" in line:
            k, v = line.split(":", 1)
            v = v.strip().split()[0] if v.strip() else ""
            if v.isdigit():
                out[k.strip()] = int(v)
    return out


def is_integral(d: np.ndarray) -> bool:
    """Whether every distance is a whole number (the exact solver then rounds bounds)."""
    return bool(np.all(d == np.round(d)))


def solve_instance(inst: TsplibInstance, time_limit_s: float = 300.0) -> dict:
    """Solve an instance: ``name``, ``n``, ``length``, ``optimal``, ``lower_bound``,
    ``gap``, ``seconds``, ``method``, ``tour`` (1-based, as TSPLIB numbers nodes)."""
    from planner.tsp import solve_tsp

    d = inst.distance_matrix()
    t = solve_tsp(d, time_limit_s=time_limit_s, integral=is_integral(d))
    return {"name": inst.name, "n": inst.n, "length": t.length_m, "optimal": t.optimal,
            "lower_bound": t.lower_bound, "gap": t.gap, "seconds": round(t.seconds, 3),
            "method": t.method, "tour": (t.order + 1).tolist()}
