"""Pairwise separation geometry: margins, separating hyperplanes and distance checks.

Two facts carry the safety argument of the CNMPC (see :mod:`cnmpc_node.ocp`):

* For any unit vector ``n``, ``n . d >= R`` implies ``|d| >= R``, so a half-space is an
  inner (conservative) approximation of the non-convex constraint ``|d|^2 >= R^2``. Because a
  half-space is convex, when both ends of a sample interval satisfy it, so does the whole
  straight chord between them.
* The true relative path ``d(t)`` leaves the chord by at most ``max|d''| dt^2 / 8`` (the
  linear-interpolation error bound), so enlarging ``r_safe`` by that much keeps the path
  itself outside ``r_safe`` between samples.
"""

from __future__ import annotations

import math

import numpy as np

from cnmpc_fleet.spec.model import GRAVITY, NmpcSpec
from cnmpc_node.model import POSITION, FloatArray

SPEED_BOUND = 6.0
"""Speed [m/s] assumed for the drag part of the acceleration bound behind the margin."""
TIE_BREAK_ANGLE = 1.5
"""Largest turn [rad] about z of a plane that blocks a pair's goal, always the same way.
Measured on circle and line swaps of 4-14 agents: 0.35-0.6 rad left four or more agents
jammed at the centre, 1.0 rad worked up to 10 agents, 1.5 rad for all of them."""
TIE_BREAK_RAMP = 20
"""Intervals over which the turn grows linearly from 0: the near future cannot move much,
the far future can go round."""
BEHIND = 0.0
"""A pair's goal is behind its plane when ``n . d_goal`` is below this [m]."""
TIE_BREAK_RANGE = 1.0
"""Only pairs whose chords come closer than ``R`` plus this [m] get turned planes: turning
a plane narrows its slab, which far-apart pairs neither need nor can always afford."""
VERTICAL_BLEND = 0.5
"""Horizontal share of a normal below which its turn direction blends towards a fixed
horizontal axis (a vertical normal has no "anticlockwise about z")."""
PLANE_EPS = 1e-9
"""Smallest length [m] divided by in the plane geometry (here and in the compiled planes)."""
FLAT_BELOW = 1e-6
"""A relative chord passing closer than this [m] to the origin has no direction to point a
plane's normal along: it gets the horizontal normal across the motion instead."""


def pair_indices(agents: int) -> tuple[np.ndarray, np.ndarray]:
    """Return the agent indices (i, l), i < l, of every pair, in a fixed order."""
    i, l_ = np.triu_indices(agents, k=1)
    return i.astype(int), l_.astype(int)


def acceleration_bound(spec: NmpcSpec, speed: float = SPEED_BOUND) -> float:
    """Bound one agent's acceleration [m/s^2] from the thrust and tilt limits and drag.

    ``|T b - g e3|^2 = T^2 + g^2 - 2 T g cos(tilt)`` is largest at a thrust bound and the
    largest tilt, which the first-order attitude loop keeps below ``acos(cos(K r) cos(K p))``
    when it starts inside those bounds.
    """
    b = spec.input_bounds
    m = spec.model
    g = GRAVITY
    roll = min(m.roll_gain * b.roll_max, math.pi / 2)
    pitch = min(m.pitch_gain * b.pitch_max, math.pi / 2)
    cos_tilt = math.cos(roll) * math.cos(pitch)
    thrust_part = max(
        math.sqrt(max(t * t + g * g - 2 * t * g * cos_tilt, 0.0))
        for t in (b.thrust_min, b.thrust_max)
    )
    return thrust_part + max(m.drag) * speed


def between_sample_margin(spec: NmpcSpec, speed: float = SPEED_BOUND) -> float:
    """Return the margin [m] added to ``r_safe`` so the path between samples stays clear.

    Two agents' relative acceleration is at most twice one agent's bound; the path departs
    from the chord between two samples by at most that times ``dt^2 / 8``.
    """
    relative = 2.0 * acceleration_bound(spec, speed)
    return relative * spec.sampling_time**2 / 8.0


def relative_positions(states: FloatArray, pairs: tuple[np.ndarray, np.ndarray]) -> FloatArray:
    """Return ``p_i - p_l`` for every pair: shape (stages, pairs, 3) from (stages, agents, 8)."""
    p = states[..., POSITION]
    return np.asarray(p[:, pairs[0]] - p[:, pairs[1]])


def closest_points(a: FloatArray, b: FloatArray) -> FloatArray:
    """Return the point of each segment ``a -> b`` closest to the origin (rows of 3)."""
    ab = b - a
    s = -_dot(a, ab) / np.maximum(_dot(ab, ab), PLANE_EPS)
    s = np.clip(s, 0.0, 1.0)
    ab *= s[..., None]
    ab += a
    return ab


def _perpendicular(ab: FloatArray) -> FloatArray:
    """Return a unit horizontal vector to the right of each motion ``ab`` (fallback normal)."""
    side = np.stack([ab[..., 1], -ab[..., 0], np.zeros_like(ab[..., 0])], axis=-1)
    norm = np.linalg.norm(side, axis=-1, keepdims=True)
    unit_x = np.broadcast_to(np.array([1.0, 0.0, 0.0]), side.shape)
    return np.where(norm > PLANE_EPS, side / np.maximum(norm, PLANE_EPS), unit_x)


def _turn_direction(n: FloatArray) -> FloatArray:
    """Return the unit direction each normal ``n`` turns towards (perpendicular to ``n``).

    For a horizontal normal this is ``e_z x n``: turning towards it is a rotation about z,
    anticlockwise seen from above, the same sense for every pair (a roundabout). A normal
    that is nearly vertical (a stacked pair) has no such sense; it tilts towards ``+x``
    (``-x`` when it points down, so the pair ``(l, i)`` gets the mirror of ``(i, l)``), which
    moves the pair apart sideways so that it can swap heights.
    """
    horizontal = np.stack([-n[..., 1], n[..., 0], np.zeros_like(n[..., 0])], axis=-1)
    weight = np.clip(1.0 - np.linalg.norm(horizontal, axis=-1) / VERTICAL_BLEND, 0.0, 1.0)
    side = np.where(n[..., 2] >= 0.0, 1.0, -1.0) * weight
    raw = horizontal + side[..., None] * np.array([1.0, 0.0, 0.0])
    raw = raw - _dot(raw, n)[..., None] * n
    norm = np.linalg.norm(raw, axis=-1, keepdims=True)
    fallback = np.broadcast_to(np.array([0.0, 1.0, 0.0]), raw.shape)
    return np.where(norm > PLANE_EPS, raw / np.maximum(norm, PLANE_EPS), fallback)


def _turn(n: FloatArray, angle: FloatArray) -> FloatArray:
    """Turn every unit normal by ``angle`` [rad] towards :func:`_turn_direction`."""
    return np.asarray(np.cos(angle)[..., None] * n + np.sin(angle)[..., None] * _turn_direction(n))


def stagewise_clearance(states: FloatArray, pairs: tuple[np.ndarray, np.ndarray]) -> FloatArray:
    """Return each pair's smallest distance [m] along each chord between samples (N, pairs)."""
    d = relative_positions(states, pairs)
    return _length(closest_points(d[:-1], d[1:]))


def chord_clearance(states: FloatArray, pairs: tuple[np.ndarray, np.ndarray]) -> float:
    """Return the smallest distance [m] between any pair along the chords between samples."""
    if pairs[0].size == 0 or len(states) < 2:
        return math.inf
    return float(np.min(stagewise_clearance(states, pairs)))


RECOVERY_SPEED = 0.5
"""Rate [m/s] at which agents found closer than ``R`` must open their distance again."""


def required_clearance(
    states: FloatArray, pairs: tuple[np.ndarray, np.ndarray], radius: float, dt: float
) -> FloatArray:
    """Return the clearance each pair's chords must keep (intervals, pairs), in 3D.

    ``radius`` (``rSafe`` plus the margin) where the pair starts that far apart; a pair that
    starts closer (after a disturbance) must not get closer and regains ``radius`` at
    :data:`RECOVERY_SPEED`, instead of making every plan unsafe.
    """
    d = relative_positions(states[:1], pairs)[0]
    now = np.linalg.norm(d, axis=-1)
    intervals = states.shape[0] - 1
    recovery = now[None, :] + RECOVERY_SPEED * dt * np.arange(intervals)[:, None]
    return np.asarray(np.minimum(radius, recovery))


def min_pair_distance(positions: FloatArray) -> float:
    """Return the smallest distance [m] between any two agents in (agents, 3) positions."""
    if positions.shape[0] < 2:
        return math.inf
    diff = positions[:, None, :] - positions[None, :, :]
    dist = np.linalg.norm(diff, axis=-1)
    dist[np.diag_indices(positions.shape[0])] = np.inf
    return float(np.min(dist))


def _dot(a: FloatArray, b: FloatArray) -> FloatArray:
    return np.asarray(np.einsum("...k,...k->...", a, b))


def split_planes(
    states: FloatArray,
    pairs: tuple[np.ndarray, np.ndarray],
    d_goal: FloatArray,
    radius: FloatArray | float,
    tie_break: float = TIE_BREAK_ANGLE,
) -> FloatArray:
    """Choose a plane per pair and sample interval that splits the two agents, in 3D.

    One unit normal ``n`` per interval and an offset at each end: agent ``i`` keeps
    ``n . p_i(k) >= c_k + R/2`` and agent ``l`` keeps ``n . p_l(k) <= c_k - R/2`` at both
    ends ``k``, so ``n . d >= R`` at both ends of the relative chord ``d = p_i - p_l``, hence
    along all of it (a half-space is convex) and ``|d| >= R`` between the samples: the 3D
    distance ``rSafe`` is defined as. The offsets may differ between the ends, so agents
    flying in file need no extra spacing.

    ``n`` points at the 3D relative chord's closest point to the origin, whatever its
    orientation: every point of the chord then has ``n . d >= |closest|``, so a guess whose
    chords clear ``R`` keeps every row (the next QP is feasible at zero step), and the
    offsets are the midpoints. (The midpoint pins a pair's middle along ``n`` to within half
    its spare distance; for a tight crowd at rest the solver moves the offsets to predicted
    middles instead, with :func:`split_at` and :mod:`cnmpc_node.coordinator`.) Stacked
    agents get (nearly) horizontal planes and agents side by side vertical ones, so a pair
    may pass over as well as beside, and a goal that is ``R`` away in 3D is reachable
    however close it is seen from above. Planes of near pairs whose goal lies behind them
    are turned by up to ``tie_break``, growing along the horizon, so symmetric crossings
    resolve into a roundabout instead of a standoff (see :func:`_turn_direction`). Returns
    (intervals, pairs, 5) rows ``(nx, ny, nz, c_left, c_right)``.
    """
    p = states[..., POSITION]
    pi, pl = p[:, pairs[0]], p[:, pairs[1]]
    d = pi - pl
    closest = closest_points(d[:-1], d[1:])
    norm = _length(closest)
    flat = norm <= FLAT_BELOW
    n = closest / np.maximum(norm, PLANE_EPS)[..., None]
    if np.any(flat):
        n[flat] = _perpendicular((d[1:] - d[:-1])[flat])
    turn = _tie_break_turn(n, d_goal, norm, radius, tie_break)
    turned = turn != 0.0
    if np.any(turned):
        m = _turn(n[turned], turn[turned])
        n[turned] = m / _length(m)[..., None]
    middle = pi + pl
    middle *= 0.5
    return np.concatenate(
        [n, _dot(n, middle[:-1])[..., None], _dot(n, middle[1:])[..., None]], axis=-1
    )


def split_at(planes: FloatArray, middle: FloatArray) -> FloatArray:
    """Return ``planes`` with each end's offset moved to pass through ``middle``.

    ``middle`` (intervals+1, pairs, 3) are the points each pair is split at (stage by
    stage), for example the middles of a predicted plan; the normals stay. Both agents of a
    pair still read the same offset ``c``, so their rows ``n . p_i >= c + R/2`` and
    ``n . p_l <= c - R/2`` still imply ``n . d >= R`` along the chord: where the split goes
    decides only who may move how far, never safety. A split away from the current plan's
    middle may leave that plan outside an agent's row; such rows share the QP's slack (see
    :mod:`cnmpc_node.sqp`), so the QP stays feasible and the rollout's check decides.
    """
    moved = planes.copy()
    moved[..., 3] = _dot(planes[..., :3], middle[:-1])
    moved[..., 4] = _dot(planes[..., :3], middle[1:])
    return moved


def _length(v: FloatArray) -> FloatArray:
    """Return the Euclidean length of each vector (last axis of 3)."""
    return np.asarray(np.sqrt(_dot(v, v)))


def _tie_break_turn(
    n: FloatArray,
    d_goal: FloatArray,
    clearance: FloatArray,
    radius: FloatArray | float,
    tie_break: float,
) -> FloatArray:
    """Return the turn [rad] about z of each plane (intervals, pairs).

    Only planes of near pairs whose goal lies behind them (the pair must swap sides) turn,
    the same way for every pair (:func:`_turn_direction`), by ``tie_break`` times a ramp
    along the horizon. The same sense for all makes crossings of many agents a roundabout;
    turning each plane towards its own goal instead was measured to jam circle swaps of 4
    and 7 agents.
    """
    ramp = np.minimum(np.arange(n.shape[0]) / TIE_BREAK_RAMP, 1.0)[:, None]
    near = clearance < np.asarray(radius) + TIE_BREAK_RANGE
    behind = np.einsum("kpj,pj->kp", n, d_goal) < BEHIND
    return np.asarray(np.where(near & behind, tie_break * ramp, 0.0))


def corridor_rows(
    planes: FloatArray,
    pairs: tuple[np.ndarray, np.ndarray],
    slots: np.ndarray,
    radius: FloatArray | float,
    agent_ids: np.ndarray | None = None,
) -> FloatArray:
    """Turn pair planes into each agent's own half-space rows ``a . p_k >= b`` per stage.

    ``planes`` (intervals, pairs, 5) come from :func:`split_planes`; ``slots`` (agents, K)
    lists the pair indices each agent honours (-1 for an empty slot), for the agents
    ``agent_ids`` (all of them, in order, when None). Stage ``k`` (1..N) carries the right
    end of interval ``k-1`` and the left end of interval ``k``; rows that do not exist
    (empty slots, the missing interval after stage N) become ``0 >= -1``. Returns
    (N, agents, 2K, 4) rows ``(ax, ay, az, b)``.
    """
    N = planes.shape[0]
    agents, K = slots.shape
    ids = np.arange(agents) if agent_ids is None else agent_ids
    rows = np.zeros((N, agents, 2 * K, 4))
    rows[..., 3] = -1.0
    valid = slots >= 0
    pair = np.where(valid, slots, 0)
    sign = np.where(pairs[0][pair] == ids[:, None], 1.0, -1.0)
    half = np.broadcast_to(np.asarray(radius, dtype=float), planes.shape[:2])[:, pair] / 2
    chosen = planes[:, pair] * sign[None, ..., None]
    where = np.broadcast_to(valid, (N, agents, K))
    right, left = rows[:, :, :K], rows[: N - 1, :, K:]
    np.copyto(right[..., :3], chosen[..., :3], where=where[..., None])
    np.copyto(right[..., 3], chosen[..., 4] + half, where=where)
    np.copyto(left[..., :3], chosen[1:, ..., :3], where=where[1:, ..., None])
    np.copyto(left[..., 3], chosen[1:, ..., 3] + half[1:], where=where[1:])
    return rows


def all_pair_slots(agents: int) -> np.ndarray:
    """Return (agents, agents-1) pair indices: every agent honours every pair it is in."""
    i, l_ = pair_indices(agents)
    slots = np.full((agents, max(agents - 1, 0)), -1, dtype=int)
    fill = np.zeros(agents, dtype=int)
    for index, (a, b) in enumerate(zip(i, l_, strict=True)):
        slots[a, fill[a]] = index
        slots[b, fill[b]] = index
        fill[a] += 1
        fill[b] += 1
    return slots
