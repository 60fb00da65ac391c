"""Foxglove viewer messages: one ``foxglove.SceneUpdate`` per step, and the report schema.

Pure: numpy, orjson and the standard library. The recorder writes what this module builds on
the MCAP topics ``/scene`` (schema ``foxglove.SceneUpdate``, JSON) and ``/report`` (schema
``swarmtrack.Report``, JSON), so a log opens in Foxglove as it is.

One scene update holds five entities, each replaced every step (same ``id``):

- ``agents``: one sphere per agent (blue), ``targets``: one cube per target (red);
- ``visibility``: agent–target edges with weight > ``EDGE_MIN_WEIGHT``, and
  ``network``: agent–agent edges (i < j) likewise. Edges are LINE_LIST primitives over the
  node positions with ``indices``; edges are bucketed into ``SHADES`` weight levels, one
  primitive per non-empty level whose colour alpha grows with the weight;
- ``sensing_band``: per target two LINE_LOOP rings (radius r_lo and r_hi) in the plane
  z = target z (for R^3 runs too: the ring is the band's equator); the ring's points are
  around the origin and its pose is at the target.

Estimation runs (issue #15, an ``EstimationScene`` given) add three entities, present every
step (empty when there is nothing to show, so the previous step's picture is replaced):

- ``estimates``: the coordinator's estimated position of every *tracked* target, a purple
  sphere (the true targets are red cubes), and a LINE_LIST from each estimate to its true
  target (the estimation error);
- ``covariance``: the 2-sigma region of each tracked target's position covariance P_pos
  (the [pos, pos] block of the filter's state covariance): semi-axes 2 sqrt(lambda_i) along
  the eigenvectors of P_pos (``covariance_axes``). R^2: a LINE_LOOP ellipse (points in the
  world frame); R^3: a translucent ellipsoid, a SpherePrimitive whose ``size`` is the
  diameters 4 sqrt(lambda_i) and whose pose's orientation is the eigenvector rotation
  (``rotation_quaternions``);
- ``measurements``: this step's sensor readings from the pose each agent measured from: a
  LINE_LIST segment per reading -- a bearing is a ray of fixed length (the band's outer
  radius, so it passes the target it saw), a range-bearing or position reading a segment to
  the measured point, which is also marked by a small sphere.

Positions are metres; R^2 runs are drawn at z = 0. Every entity carries every primitive array
the official schema requires (``PRIMITIVE_KINDS``, empty or not) and every line its ``colors``.
``scene_schema()`` and ``poses_schema()`` are the official schemas as published in npm
``@foxglove/schemas`` (worldsim/schemas/), which the log embeds; ``poses_json`` writes the
``/agents`` and ``/targets`` poses (``foxglove.PosesInFrame``), ``report_json`` the ``/report``
JSON (the report's twin fields, worldsim.twins, and the agents' speeds).
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path
from typing import Any

import numpy as np
import orjson

from swarm.arrays import as_points
from worldsim import twins

SCENE_SCHEMA_NAME = "foxglove.SceneUpdate"
REPORT_SCHEMA_NAME = "swarmtrack.Report"
POSES_SCHEMA_NAME = "foxglove.PosesInFrame"
FRAME_ID = "world"
EDGE_MIN_WEIGHT = 1e-3
SHADES = 5
RING_POINTS = 32

AGENT_COLOR = (0.12, 0.47, 0.71)
TARGET_COLOR = (0.84, 0.15, 0.16)
VISIBILITY_COLOR = (0.17, 0.63, 0.17)
NETWORK_COLOR = (1.0, 0.5, 0.05)
BAND_COLOR = (0.58, 0.40, 0.74)
ESTIMATE_COLOR = (0.55, 0.0, 0.55)
COVARIANCE_COLOR = (0.80, 0.25, 0.80)
MEASUREMENT_COLOR = (0.09, 0.75, 0.81)
SIGMAS = 2.0  # the covariance regions drawn: 2-sigma
ELLIPSE_POINTS = 48

# The scene is written straight to JSON text from templates: a SceneUpdate of 100 agents is
# ~1,500 points, and json.dumps of the equivalent dicts costs several times more. One
# %-format call fills all the points of an array (templates joined once, cached), and
# coordinates are written with 6 decimals (the micrometre; "%.6f" costs half of repr).
_POINT2 = '{"x":%.6f,"y":%.6f,"z":0.0}'
_POINT3 = '{"x":%.6f,"y":%.6f,"z":%.6f}'
_SIZE = '{"x":%r,"y":%r,"z":%r}'
_COLOR = '{"r":%r,"g":%r,"b":%r,"a":%r}'
_ORIGIN = '{"position":{"x":0.0,"y":0.0,"z":0.0},"orientation":{"x":0.0,"y":0.0,"z":0.0,"w":1.0}}'
_SOLID = ('{"pose":{"position":%s,"orientation":{"x":0.0,"y":0.0,"z":0.0,"w":1.0}},'
          '"size":%s,"color":%s}')
_LINE = ('{"type":%d,"pose":' + _ORIGIN + ',"thickness":%r,"scale_invariant":false,'
         '"points":%s,"color":%s,"colors":[],"indices":[%s]}')
_POSED_LINE = ('{"type":%d,"pose":{"position":%s,"orientation":{"x":0.0,"y":0.0,"z":0.0,'
               '"w":1.0}},"thickness":%r,"scale_invariant":false,"points":%s,"color":%s,'
               '"colors":[],"indices":[]}')
LINE_LOOP, LINE_LIST = 1, 2


def _point_args(points: np.ndarray) -> tuple[str, tuple[float, ...]]:
    """The point template for the rows' dimension (R^2: z = 0 written as is) and the
    coordinates flattened row by row."""
    pts = np.asarray(points, dtype=float)
    return (_POINT3 if pts.ndim == 2 and pts.shape[1] == 3 else _POINT2), tuple(
        pts.ravel().tolist())


@lru_cache(maxsize=256)
def _joined(template: str, count: int) -> str:
    """``count`` copies of ``template`` joined by commas (one %-format fills them all)."""
    return ",".join([template] * count)


def _points(points: np.ndarray) -> str:
    """The Foxglove points of the rows of ``points``, comma-separated: one format call."""
    template, coords = _point_args(points)
    return _joined(template, len(points)) % coords


def _color(rgb: tuple[float, float, float], a: float = 1.0) -> str:
    return _COLOR % (float(rgb[0]), float(rgb[1]), float(rgb[2]), round(float(a), 4))


def _solids(points: np.ndarray, size: float, rgb: tuple[float, float, float]) -> list[str]:
    """Sphere or cube primitives of edge ``size`` metres centred on each row of ``points``."""
    if len(points) == 0:
        return []
    point, coords = _point_args(points)
    template = _SOLID % (point, _SIZE % (size, size, size), _color(rgb))
    return [_joined(template, len(points)) % coords]


@lru_cache(maxsize=8)
def _number_table(size: int) -> np.ndarray:
    """b"i," padded with spaces to one width, for i < size (JSON allows the spaces)."""
    width = len(str(size)) + 1
    return np.array([f"{i},".ljust(width).encode() for i in range(size)], dtype=f"S{width}")


def _int_list(values: np.ndarray, size: int) -> str:
    """Comma-separated ints in [0, size): a table look-up in numpy, not a format per int."""
    table = _number_table(1 << max(6, int(size - 1).bit_length()))
    return table[values.ravel()].tobytes().decode().rstrip(", ")


def _edge_lines(nodes: str, count: int, pairs: np.ndarray, weights: np.ndarray,
                rgb: tuple[float, float, float], thickness: float) -> list[str]:
    """LINE_LIST primitives, one per weight shade, indexing into the ``count`` points
    ``nodes`` (``_points`` of them); weights in (EDGE_MIN_WEIGHT, 1]."""
    points = "[" + nodes + "]"
    levels = np.minimum((weights * SHADES).astype(int), SHADES - 1)
    lines = []
    for level in range(SHADES):
        chunk = pairs[levels == level]
        if len(chunk):
            alpha = 0.2 + 0.8 * (level + 1) / SHADES
            lines.append(_LINE % (LINE_LIST, thickness, points, _color(rgb, alpha),
                                  _int_list(chunk, count)))
    return lines


def visibility_lines(agents: np.ndarray, targets: np.ndarray, weights: Any,
                     thickness: float, nodes: tuple[str, str] | None = None) -> list[str]:
    """Agent-target edges from an (n, m) weight matrix; node j of targets is n + j.
    ``nodes``: the agents' and targets' ``_points`` if already made."""
    if weights is None:
        return []
    w = _checked_weights(weights, (len(agents), len(targets)), "visibility_weights")
    i, j = np.nonzero(w > EDGE_MIN_WEIGHT)
    if len(i) == 0:
        return []
    a, o = nodes or (_points(agents), _points(targets))
    return _edge_lines(",".join(filter(None, (a, o))), len(agents) + len(targets),
                       np.stack([i, j + len(agents)], axis=1), np.minimum(w[i, j], 1.0),
                       VISIBILITY_COLOR, thickness)


@lru_cache(maxsize=8)
def _upper(n: int) -> tuple[np.ndarray, np.ndarray]:
    return np.triu_indices(n, k=1)


def network_lines(agents: np.ndarray, weights: Any, thickness: float,
                  nodes: str | None = None) -> list[str]:
    """Agent-agent edges (i < j) from an (n, n) weight matrix (``nodes``: as above)."""
    if weights is None:
        return []
    w = _checked_weights(weights, (len(agents), len(agents)), "network_weights")
    i, j = _upper(len(agents))
    upper = w[i, j]
    keep = upper > EDGE_MIN_WEIGHT
    if not keep.any():
        return []
    return _edge_lines(_points(agents) if nodes is None else nodes, len(agents),
                       np.stack([i[keep], j[keep]], axis=1), np.minimum(upper[keep], 1.0),
                       NETWORK_COLOR, thickness)


def _checked_weights(weights: Any, shape: tuple[int, int], name: str) -> np.ndarray:
    """The weights as floats of ``shape`` (NaN compares false: no edge; > 1 counts as 1)."""
    w = np.asarray(weights, dtype=float)
    if w.shape != shape:
        raise ValueError(f"{name}: expected shape {shape}, got {w.shape}")
    return w


_RING = np.array([[math.cos(a), math.sin(a)]
                  for a in np.linspace(0.0, 2 * math.pi, RING_POINTS, endpoint=False)])


@lru_cache(maxsize=32)
def _rings_template(radii: tuple[float, ...], thickness: float, dim: int) -> str:
    """The LINE_LOOP rings of one target, points fixed around the origin and the pose's
    position left as a point placeholder (the target): only that changes from step to
    step."""
    point = _POINT3 if dim == 3 else _POINT2
    color = _color(BAND_COLOR, 0.6)
    return ",".join(_POSED_LINE % (LINE_LOOP, point, thickness, "[" + _points(r * _RING) + "]",
                                   color) for r in radii)


def band_rings(targets: np.ndarray, band: tuple[float, float] | None,
               thickness: float) -> list[str]:
    """Two LINE_LOOP rings per target at the band's radii (metres), posed at the target."""
    if band is None or len(targets) == 0:
        return []
    o = np.asarray(targets, dtype=float)
    radii = tuple(float(r) for r in band)
    template = _rings_template(radii, float(thickness), o.shape[1])
    poses = np.repeat(o, len(radii), axis=0)  # each target once per ring
    return [_joined(template, len(o)) % tuple(poses.ravel().tolist())]


# --------------------------------------------------------------------------- estimation
@dataclass(frozen=True)
class EstimationScene:
    """What an estimation run's scene shows of one step (module doc); lengths in metres.

    tracked (m,) bool, positions (m, d) the estimates, covariances (m, d, d) their position
    covariance blocks (rows of untracked targets are ignored); the measurement segments
    ray_starts / ray_ends (k, d) and the measured points (p, d)."""

    tracked: np.ndarray
    positions: np.ndarray
    covariances: np.ndarray
    ray_starts: np.ndarray
    ray_ends: np.ndarray
    points: np.ndarray

    @classmethod
    def empty(cls, dim: int) -> EstimationScene:
        """Nothing to show (no estimates, no measurements yet): the entities are emptied."""
        rows = np.zeros((0, dim))
        return cls(np.zeros(0, dtype=bool), rows, np.zeros((0, dim, dim)), rows, rows, rows)


def covariance_axes(covariances: Any, sigmas: float = SIGMAS) -> tuple[np.ndarray, np.ndarray]:
    """The ``sigmas``-sigma ellipse (ellipsoid) of each covariance (..., d, d): semi-axes
    (..., d), largest first, ``sigmas * sqrt(lambda_i)`` (negative round-off eigenvalues count
    as 0), and the axes (..., d, d) whose column i is the unit direction of semi-axis i, a
    proper rotation (det +1). Vectorised: one ``eigh`` over the stack."""
    c = np.asarray(covariances, dtype=float)
    if c.ndim < 2 or c.shape[-1] != c.shape[-2] or c.shape[-1] not in (2, 3):
        raise ValueError(f"covariances: expected shape (..., d, d) with d in (2, 3), got {c.shape}")
    if not np.isfinite(c).all():
        raise ValueError("covariances: expected finite values")
    values, vectors = np.linalg.eigh(0.5 * (c + np.swapaxes(c, -1, -2)))
    values, vectors = values[..., ::-1], vectors[..., ::-1].copy()
    flip = np.linalg.det(vectors) < 0
    vectors[flip, :, -1] *= -1.0  # a reflection: turn the last axis round
    return sigmas * np.sqrt(np.clip(values, 0.0, None)), vectors


def rotation_quaternions(rotations: Any) -> np.ndarray:
    """Unit quaternions (k, 4) as (x, y, z, w), w >= 0, of rotation matrices (k, 3, 3) or
    (k, 2, 2) (a rotation about z). Shepperd's method, vectorised: each row uses the
    largest of w, x, y, z to divide by, so no case loses precision."""
    r = np.asarray(rotations, dtype=float)
    if r.ndim != 3 or r.shape[1:] not in ((2, 2), (3, 3)):
        raise ValueError(f"rotations: expected shape (k, 3, 3) or (k, 2, 2), got {r.shape}")
    if r.shape[1] == 2:
        full = np.zeros((len(r), 3, 3))
        full[:, :2, :2], full[:, 2, 2] = r, 1.0
        r = full
    m00, m11, m22 = r[:, 0, 0], r[:, 1, 1], r[:, 2, 2]
    big = np.stack([m00 + m11 + m22, m00 - m11 - m22, m11 - m00 - m22, m22 - m00 - m11], axis=1)
    case = np.argmax(big, axis=1)
    s = 2.0 * np.sqrt(np.maximum(1.0 + big[np.arange(len(r)), case], 1e-300))
    a, b, c = r[:, 2, 1] - r[:, 1, 2], r[:, 0, 2] - r[:, 2, 0], r[:, 1, 0] - r[:, 0, 1]
    d, e, f = r[:, 0, 1] + r[:, 1, 0], r[:, 0, 2] + r[:, 2, 0], r[:, 1, 2] + r[:, 2, 1]
    quarter = s / 4.0
    # rows (w, x, y, z) of each case: the largest component is s/4, the others from a..f / s
    cases = np.stack([np.stack([quarter, a / s, b / s, c / s], axis=1),
                      np.stack([a / s, quarter, d / s, e / s], axis=1),
                      np.stack([b / s, d / s, quarter, f / s], axis=1),
                      np.stack([c / s, e / s, f / s, quarter], axis=1)], axis=1)
    wxyz = cases[np.arange(len(r)), case]
    wxyz /= np.linalg.norm(wxyz, axis=1, keepdims=True)
    wxyz[wxyz[:, 0] < 0] *= -1.0
    return wxyz[:, [1, 2, 3, 0]]


_CIRCLE = np.stack([np.cos(np.linspace(0.0, 2 * math.pi, ELLIPSE_POINTS, endpoint=False)),
                    np.sin(np.linspace(0.0, 2 * math.pi, ELLIPSE_POINTS, endpoint=False))], axis=1)


def ellipse_points(centres: Any, covariances: Any, sigmas: float = SIGMAS,
                   count: int = ELLIPSE_POINTS) -> np.ndarray:
    """(k, count, 2): points of the ``sigmas``-sigma ellipse of each 2x2 covariance around its
    centre (k, 2): c + V diag(semi) [cos t, sin t] (every point p has
    (p - c)^T P^-1 (p - c) = sigmas^2)."""
    semi, axes = covariance_axes(covariances, sigmas)
    t = np.linspace(0.0, 2 * math.pi, count, endpoint=False)
    circle = _CIRCLE if count == ELLIPSE_POINTS else np.stack([np.cos(t), np.sin(t)], axis=1)
    local = circle[None, :, :] * semi[:, None, :]  # (k, count, 2) along the principal axes
    return np.asarray(centres, dtype=float)[:, None, :] + np.einsum("kij,knj->kni", axes, local)


_ELLIPSOID = ('{"pose":{"position":%s,"orientation":{"x":%%.9g,"y":%%.9g,"z":%%.9g,"w":%%.9g}},'
              '"size":{"x":%%.9g,"y":%%.9g,"z":%%.9g},"color":%s}')
_LOOP = ('{"type":1,"pose":' + _ORIGIN + ',"thickness":%r,"scale_invariant":false,'
         '"points":[%s],"color":%s,"colors":[],"indices":[]}')
_PAIRS = ('{"type":2,"pose":' + _ORIGIN + ',"thickness":%r,"scale_invariant":false,'
          '"points":[%s],"color":%s,"colors":[],"indices":[]}')


def _segments(starts: np.ndarray, ends: np.ndarray, rgb: tuple[float, float, float],
              alpha: float, thickness: float) -> list[str]:
    """One LINE_LIST primitive of the segments start_i -> end_i (none when there are none)."""
    if len(starts) == 0:
        return []
    pairs = np.stack([starts, ends], axis=1).reshape(-1, starts.shape[1])
    return [_PAIRS % (thickness, _points(pairs), _color(rgb, alpha))]


def covariance_primitives(positions: np.ndarray, covariances: np.ndarray,
                          thickness: float) -> tuple[str, list[str]]:
    """The 2-sigma regions: ("lines", LINE_LOOP ellipses) in R^2, ("spheres", ellipsoids)
    in R^3; ``positions`` (k, d) and ``covariances`` (k, d, d) of the tracked targets."""
    dim = positions.shape[1]
    if dim == 2:
        if len(positions) == 0:
            return "lines", []
        loops = ellipse_points(positions, covariances)
        template = _LOOP % (thickness, _joined(_POINT2, ELLIPSE_POINTS), _color(COVARIANCE_COLOR, 0.9))
        return "lines", [_joined(template, len(loops)) % tuple(loops.ravel().tolist())]
    if len(positions) == 0:
        return "spheres", []
    semi, axes = covariance_axes(covariances)
    quats = rotation_quaternions(axes)
    template = _ELLIPSOID % (_POINT3, _color(COVARIANCE_COLOR, 0.3))
    rows = np.concatenate([positions, quats, 2.0 * semi], axis=1)  # size = the diameters
    return "spheres", [_joined(template, len(rows)) % tuple(rows.ravel().tolist())]


def estimation_entities(step: int, t_ns: int, view: EstimationScene, targets: np.ndarray,
                        marker_size: float) -> list[str]:
    """The ``estimates``, ``covariance`` and ``measurements`` entities of one step."""
    dim = targets.shape[1]
    tracked = np.asarray(view.tracked, dtype=bool)
    est = np.asarray(view.positions, dtype=float).reshape(-1, dim)
    cov = np.asarray(view.covariances, dtype=float).reshape(-1, dim, dim)
    if not (len(tracked) == len(est) == len(cov)):
        raise ValueError(f"estimation: tracked, positions and covariances need one row per "
                         f"target, got {len(tracked)}, {len(est)}, {len(cov)}")
    est, cov = est[tracked], cov[tracked]
    thin = marker_size / 5.0
    marks = _solids(est, 0.6 * marker_size, ESTIMATE_COLOR)
    errors = (_segments(est, targets[tracked], ESTIMATE_COLOR, 0.8, thin / 2)
              if len(targets) == len(tracked) else [])
    kind, regions = covariance_primitives(est, cov, thin / 2)
    starts = np.asarray(view.ray_starts, dtype=float).reshape(-1, dim)
    ends = np.asarray(view.ray_ends, dtype=float).reshape(-1, dim)
    points = np.asarray(view.points, dtype=float).reshape(-1, dim)
    return [
        _entity_parts("estimates", step, t_ns, (("spheres", marks), ("lines", errors))),
        _entity_parts("covariance", step, t_ns, ((kind, regions),)),
        _entity_parts("measurements", step, t_ns, (
            ("lines", _segments(starts, ends, MEASUREMENT_COLOR, 0.6, thin / 2)),
            ("spheres", _solids(points, 0.4 * marker_size, MEASUREMENT_COLOR)))),
    ]


# Every primitive array of a SceneEntity, in the order the official schema lists them: it
# requires them all, empty or not.
PRIMITIVE_KINDS = ("arrows", "cubes", "spheres", "cylinders", "lines", "triangles", "texts",
                   "models")
_ENTITY_HEAD = ('{"timestamp":{"sec":%d,"nsec":%d},"frame_id":"' + FRAME_ID + '","id":"%s",'
                '"lifetime":{"sec":0,"nsec":0},"frame_locked":false,'
                '"metadata":[{"key":"step","value":"%d"}]')


def _entity_parts(name: str, step: int, t_ns: int,
                  parts: tuple[tuple[str, list[str]], ...]) -> str:
    """An entity with its primitives by kind (kind, primitives); every other kind empty."""
    sec, nsec = divmod(int(t_ns), 1_000_000_000)
    by_kind: dict[str, list[str]] = {}
    for kind, prims in parts:
        by_kind.setdefault(kind, []).extend(prims)
    body = "".join(f',"{kind}":[{",".join(by_kind.get(kind, ()))}]' for kind in PRIMITIVE_KINDS)
    return _ENTITY_HEAD % (sec, nsec, name, int(step)) + body + "}"


def _entity(name: str, step: int, t_ns: int, kind: str, primitives: list[str]) -> str:
    return _entity_parts(name, step, t_ns, ((kind, primitives),))


def scene_json(step: int, t_ns: int, agents: Any, targets: Any, visibility_weights: Any,
               network_weights: Any, sensing_band: tuple[float, float] | None,
               marker_size: float, estimation: EstimationScene | None = None) -> bytes:
    """The ``foxglove.SceneUpdate`` of step ``step`` as compact JSON bytes.

    agents (n, d) and targets (m, d) in metres, d in {2, 3}; weights in [0, 1] or None;
    sensing_band (r_lo, r_hi) in metres or None; marker_size is the sphere/cube edge (m);
    estimation: an estimation run's estimates and measurements (None: not one, and the
    scene is the five entities only).
    """
    if int(t_ns) < 0:
        raise ValueError(f"t_ns: expected int nanoseconds >= 0, got {t_ns!r}")
    x, o = as_points(agents, "agent_positions"), as_points(targets, "target_positions")
    size = float(marker_size)
    thin = size / 5.0
    xs, os_ = _points(x), _points(o)  # each node array formatted once
    entities = [
        _entity("agents", step, t_ns, "spheres", _solids(x, size, AGENT_COLOR)),
        _entity("targets", step, t_ns, "cubes", _solids(o, size, TARGET_COLOR)),
        _entity("visibility", step, t_ns, "lines",
                visibility_lines(x, o, visibility_weights, thin, (xs, os_))),
        _entity("network", step, t_ns, "lines",
                network_lines(x, network_weights, thin, xs)),
        _entity("sensing_band", step, t_ns, "lines", band_rings(o, sensing_band, thin)),
    ]
    if estimation is not None:
        entities += estimation_entities(step, t_ns, estimation, o, size)
    return ('{"deletions":[],"entities":[' + ",".join(entities) + "]}").encode()


def scene_update(step: int, t_ns: int, agents: Any, targets: Any, visibility_weights: Any,
                 network_weights: Any, sensing_band: tuple[float, float] | None,
                 marker_size: float, estimation: EstimationScene | None = None) -> dict:
    """``scene_json`` as a dict (same arguments)."""
    return json.loads(scene_json(step, t_ns, agents, targets, visibility_weights,
                                 network_weights, sensing_band, marker_size, estimation))


SCHEMA_DIR = Path(__file__).with_name("schemas")


@lru_cache(maxsize=8)
def official_schema(name: str) -> dict:
    """The official JSON schema ``name`` (``foxglove.SceneUpdate``, ``foxglove.PosesInFrame``)
    as published in the npm package ``@foxglove/schemas`` (worldsim/schemas/, kept current
    by tests/test_foxglove_official.py). Callers must not modify it."""
    path = SCHEMA_DIR / f"{name}.json"
    if not path.is_file():
        raise ValueError(f"no official Foxglove schema {name!r} in {SCHEMA_DIR.name}/")
    return json.loads(path.read_text())


def scene_schema() -> dict:
    """The ``/scene`` channel's schema: the official ``foxglove.SceneUpdate``."""
    return official_schema(SCENE_SCHEMA_NAME)


def poses_schema() -> dict:
    """The ``/agents`` and ``/targets`` channels' schema: the official ``foxglove.PosesInFrame``."""
    return official_schema(POSES_SCHEMA_NAME)


_POSE = '{"position":%s,"orientation":{"x":0.0,"y":0.0,"z":0.0,"w":1.0}}'


def poses_json(t_ns: int, points: Any) -> bytes:
    """A ``foxglove.PosesInFrame`` in the ``world`` frame: one pose per row of ``points``
    (n, d) in metres, identity orientation (R^2 at z = 0)."""
    sec, nsec = divmod(int(t_ns), 1_000_000_000)
    pts = np.asarray(points, dtype=float)
    body = (_joined(_POSE % (_POINT3 if pts.ndim == 2 and pts.shape[1] == 3 else _POINT2),
                    len(pts)) % tuple(pts.ravel().tolist())) if len(pts) else ""
    return (f'{{"timestamp":{{"sec":{sec},"nsec":{nsec}}},"frame_id":"{FRAME_ID}",'
            f'"poses":[{body}]}}').encode()


def report_schema() -> dict:
    """The ``/report`` channel's schema (``swarmtrack.Report``): a StepReport in the twin's
    form (worldsim.twins: one type per field, times as {sec, nsec}, no nulls) plus the
    per-agent ``speeds`` (m/s, in the order of ``agents``) when known."""
    out = twins.schema("StepReport")
    out["title"] = REPORT_SCHEMA_NAME
    del out["properties"][twins.WIRE]
    out["properties"]["speeds"] = {"type": "array", "items": {"type": "number"}}
    out["required"] = [k for k in twins.strict_schema("StepReport")["required"] if k != twins.WIRE]
    return out


def report_json(report: dict[str, Any], speeds: Any = None) -> bytes:
    """A step report (``StepReport.to_dict()``) as the ``/report`` JSON; ``speeds`` (n,) the
    agents' speeds over the step, or None. Raises ValueError for a report that is not one."""
    view = twins.report_fields(report)
    if speeds is not None:
        values = [float(v) for v in np.asarray(speeds, dtype=float).ravel()]
        if all(math.isfinite(v) for v in values):
            view["speeds"] = values
    return orjson.dumps(view)
