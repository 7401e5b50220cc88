"""Thrusters: layouts, thrust allocation, limits, first-order dynamics and rate limits.

A layout (model files: ``thrusters:``) lists a vessel's thrusters. Each contributes one or two
*extended force* variables (Fossen 2021, ch. 11.2): a fixed propeller or a tunnel thruster its
thrust along its axis; a main propeller with a rudder (CyberShip II, Skjetne, Smogeli and
Fossen 2004) its thrust along x plus the rudder's lateral force, bounded independently
(simplification: the rudder's lift is taken as available at any thrust, as at design flow).
Variable j at (x_j, y_j) with unit direction (d_x, d_y) gives the column
``[d_x, d_y, x_j d_y - y_j d_x]`` of the configuration matrix B, and ``tau = B f``.

Allocation (:class:`Allocator`): the weighted pseudo-inverse ``f = W^-1 B^T (B W^-1 B^T)^+ tau``
with *redistribution* for saturation (Durham's redistributed pseudo-inverse, see Fossen 2021,
ch. 11.2.3): variables outside their bounds are clipped and fixed, and the rest of the wrench
is re-allocated over the remaining free variables, until none violates its bounds. Should
that reverse the sign of a DOF the layout can produce (clipping one propeller of a pair can
turn a yaw command into the opposite surge), the pseudo-inverse solution scaled into the
bounds is used instead: smaller, but in the commanded direction.

Redistribution can fix the wrong variables near the edge of the attainable set and miss a wrench
the layout can produce. When it leaves a residual, :meth:`Allocator._exact` decides whether the
wrench is attainable (the zonotope {B f : lower <= f <= upper} as half-spaces) and, if it is,
returns the exact allocation of least weighted norm, min f^T W f s.t. B f = tau,
lower <= f <= upper (the quadratic-programming formulation of constrained linear control
allocation: Johansen and Fossen 2013, "Control allocation - A survey", Automatica 49(5),
1087-1103; Fossen 2021, ch. 11.2), solved exactly by enumerating the active sets. So every
attainable wrench comes out exactly: the pseudo-inverse when it is inside the bounds (the
minimum-norm solution), the redistribution when that is exact (not always the minimum-norm
one), else the minimum-norm solution (for a layout that cannot produce every DOF: of the part
of the wrench it can produce). An unattainable wrench keeps the redistribution (or the
scaled pseudo-inverse), as before, and every step whose pseudo-inverse left the bounds counts
as saturated. The result never has NaN or a variable outside its bounds.

Dynamics (:class:`ThrusterBank`): every variable follows its allocated value through a
first-order lag ``T f_dot = f_cmd - f`` discretised exactly over the sample interval h
(``f_k = f_cmd + (f_{k-1} - f_cmd) e^{-h/T}``, so 63.2 % of a step after one time constant),
then a rate limit ``|f_k - f_{k-1}| <= rate h``. The thrust so reached is applied over the
next interval (zero-order hold, like the command).
"""
from __future__ import annotations

import itertools
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from enum import Enum
from operator import le, mul
from typing import Any

import numpy as np

from vessel_formation.errors import ConfigError
from vessel_formation.validate import as_float, as_mapping, as_str, check_keys

DOF_NAMES = ('surge', 'sway', 'yaw')


class ThrusterType(str, Enum):
    FIXED = 'fixed'                      # thrust along angle_deg
    TUNNEL = 'tunnel'                    # lateral thrust (angle 90 deg)
    RUDDER_PROPELLER = 'rudder_propeller'  # thrust along x plus a rudder's lateral force


@dataclass(frozen=True)
class Thruster:
    """One thruster: position [m] in the body frame, limits [N], lag [s], rate [N/s]."""

    name: str
    type: ThrusterType
    x_m: float
    y_m: float
    max_n: float
    max_reverse_n: float
    time_constant_s: float
    rate_n_s: float
    angle_deg: float = 0.0
    max_lateral_n: float = 0.0

    def to_config(self) -> dict[str, Any]:
        out: dict[str, Any] = {'name': self.name, 'type': self.type.value, 'x_m': self.x_m,
                               'y_m': self.y_m, 'max_n': self.max_n,
                               'max_reverse_n': self.max_reverse_n,
                               'time_constant_s': self.time_constant_s,
                               'rate_n_s': self.rate_n_s}
        if self.type is ThrusterType.FIXED:
            out['angle_deg'] = self.angle_deg
        if self.type is ThrusterType.RUDDER_PROPELLER:
            out['max_lateral_n'] = self.max_lateral_n
        return out


@dataclass(frozen=True)
class ThrusterLayout:
    """A vessel's thrusters and the extended-force view of them."""

    thrusters: tuple[Thruster, ...]

    def variables(self) -> list[tuple[str, float, float, float, float, float, float, float]]:
        """(label, dx, dy, x, y, lower, upper, time constant, rate) per force variable."""
        out = []
        for th in self.thrusters:
            if th.type is ThrusterType.RUDDER_PROPELLER:
                out.append((f'{th.name}.thrust', 1.0, 0.0, th.x_m, th.y_m, -th.max_reverse_n,
                            th.max_n, th.time_constant_s, th.rate_n_s))
                out.append((f'{th.name}.rudder', 0.0, 1.0, th.x_m, th.y_m, -th.max_lateral_n,
                            th.max_lateral_n, th.time_constant_s, th.rate_n_s))
            else:
                a = math.pi / 2 if th.type is ThrusterType.TUNNEL else math.radians(th.angle_deg)
                out.append((th.name, math.cos(a), math.sin(a), th.x_m, th.y_m,
                            -th.max_reverse_n, th.max_n, th.time_constant_s, th.rate_n_s))
        return out

    @property
    def B(self) -> np.ndarray:
        """Configuration matrix (3, r): tau = B f."""
        cols = [[dx, dy, x * dy - y * dx] for _, dx, dy, x, y, *_ in self.variables()]
        return np.array(cols, dtype=float).T

    def missing_dofs(self) -> list[str]:
        """DOFs no combination of the thrusters can produce (independently of the others)."""
        B = self.B
        out = []
        for i, name in enumerate(DOF_NAMES):
            e = np.zeros(3)
            e[i] = 1.0
            x, *_ = np.linalg.lstsq(B, e, rcond=None)
            if np.linalg.norm(B @ x - e) > 1e-9:
                out.append(name)
        return out

    def to_config(self) -> list[dict[str, Any]]:
        return [th.to_config() for th in self.thrusters]


def layout_from_config(cfg: Any, fld: str) -> ThrusterLayout:
    """Validate a ``thrusters:`` list (limits, time constants and rates > 0)."""
    if not isinstance(cfg, list) or not cfg:
        raise ConfigError(fld, 'must be a non-empty list of thrusters', value=cfg)
    out = []
    names = set()
    for i, th in enumerate(cfg):
        where = f'{fld}[{i}]'
        th = as_mapping(th, where)
        kind = ThrusterType(as_str(th.get('type'), f'{where}.type',
                                   choices=[t.value for t in ThrusterType]))
        opt = ['angle_deg'] if kind is ThrusterType.FIXED else []
        req = ['name', 'type', 'x_m', 'y_m', 'max_n', 'max_reverse_n', 'time_constant_s',
               'rate_n_s']
        if kind is ThrusterType.RUDDER_PROPELLER:
            req.append('max_lateral_n')
        check_keys(th, where, required=req, optional=opt)
        name = as_str(th['name'], f'{where}.name')
        if name in names:
            raise ConfigError(f'{where}.name', 'duplicate thruster name', value=name)
        names.add(name)

        def pos(key: str, th: Mapping[str, Any] = th, where: str = where) -> float:
            return as_float(th[key], f'{where}.{key}', min_value=0.0, strict_min=True)
        out.append(Thruster(
            name=name, type=kind, x_m=as_float(th['x_m'], f'{where}.x_m'),
            y_m=as_float(th['y_m'], f'{where}.y_m'), max_n=pos('max_n'),
            max_reverse_n=pos('max_reverse_n'), time_constant_s=pos('time_constant_s'),
            rate_n_s=pos('rate_n_s'),
            angle_deg=as_float(th.get('angle_deg', 0.0), f'{where}.angle_deg'),
            max_lateral_n=pos('max_lateral_n') if kind is ThrusterType.RUDDER_PROPELLER
            else 0.0))
    return ThrusterLayout(tuple(out))


class Allocator:
    """Weighted pseudo-inverse allocation with redistribution under saturation."""

    def __init__(self, layout: ThrusterLayout, weights: Sequence[float] | None = None) -> None:
        var = layout.variables()
        self.B = layout.B
        self.r = self.B.shape[1]
        self.lower = np.array([v[5] for v in var])
        self.upper = np.array([v[6] for v in var])
        w = np.ones(self.r) if weights is None else np.asarray(weights, dtype=float)
        self._winv_sqrt = 1.0 / np.sqrt(w)
        self._pinv: dict[tuple[bool, ...], np.ndarray] = {}
        self._prow: dict[tuple[bool, ...], list[tuple[int, tuple[float, ...]]]] = {}
        #: the redistribution's data per free set, keyed by its bit mask (:meth:`_pass`)
        self._passes: dict[int, tuple[list[tuple[int, float, float, float]],
                                      list[tuple[int, int, float, float, float, float,
                                                 float]]]] = {}
        self._all = (True,) * self.r
        #: (index, bit, lower, upper) per variable, the mask of all of them
        self._vars = [(i, 1 << i, lo, hi) for i, (lo, hi) in
                      enumerate(zip(self.lower.tolist(), self.upper.tolist(), strict=True))]
        self._all_mask = (1 << self.r) - 1
        #: the plain pseudo-inverse's rows (every variable's, in order), plain floats
        self._full_rows: list[tuple[float, ...]] | None = None
        self._lower, self._upper = self.lower.tolist(), self.upper.tolist()
        self._cols = [tuple(c) for c in self.B.T.tolist()]
        self._brows = [tuple(r) for r in self.B.tolist()]
        self._w = w.tolist()
        self._hs: list[tuple[float, float, float, float, float]] | None = None
        self._proj: list[tuple[float, ...]] | None = None
        self._sets: list[Any] | None = None

    def _p(self, free: tuple[bool, ...]) -> np.ndarray:
        p = self._pinv.get(free)
        if p is None:
            idx = np.flatnonzero(free)
            s = self._winv_sqrt[idx]
            p = s[:, None] * np.linalg.pinv(self.B[:, idx] * s[None, :], rcond=1e-10)
            self._pinv[free] = p
        return p

    def _rows(self, free: tuple[bool, ...]) -> list[tuple[int, tuple[float, ...]]]:
        """(variable index, pseudo-inverse row) of the free variables, plain floats."""
        rows = self._prow.get(free)
        if rows is None:
            idx = [i for i, x in enumerate(free) if x]
            rows = list(zip(idx, (tuple(r) for r in self._p(free).tolist()), strict=True))
            self._prow[free] = rows
        return rows

    def _pass(self, mask: int) -> tuple[list[tuple[int, float, float, float]],
                                        list[tuple[int, int, float, float, float, float, float]]]:
        """What a redistribution pass over the free set ``mask`` (bit i: variable i free) reads:
        (variable index, its column of B) of the fixed variables and (variable index, bit,
        pseudo-inverse row, lower, upper) of the free ones, in order, plain floats."""
        entry = self._passes.get(mask)
        if entry is None:
            free = tuple(bool(mask >> i & 1) for i in range(self.r))
            fixed = [(j, *self._cols[j]) for j, x in enumerate(free) if not x]
            rows = [(i, 1 << i, *row, self._lower[i], self._upper[i])
                    for i, row in self._rows(free)]
            entry = self._passes[mask] = (fixed, rows)
        return entry

    def allocate(self, tau: Any) -> tuple[np.ndarray, bool]:
        """(f, saturated): extended forces inside their bounds for the wrench ``tau``."""
        f, sat = self.allocate_floats(*(float(x) for x in tau))
        return np.array(f), sat

    def allocate_floats(self, t1: float, t2: float, t3: float) -> tuple[list[float], bool]:
        """:meth:`allocate` in plain floats (it runs at every sample of every vessel)."""
        lower, upper = self._lower, self._upper
        # the plain pseudo-inverse first (its rows are every variable's, in order)
        rows = self._full_rows
        if rows is None:
            rows = self._full_rows = [row for _, row in self._rows(self._all)]
        full = [a * t1 + b * t2 + c * t3 for a, b, c in rows]
        if all(map(le, lower, full)) and all(map(le, full, upper)):    # lo <= x <= hi
            return full, False
        # redistribution; its first pass (every variable free, the whole wrench) is ``full``
        # clipped. The free set is a bit mask (bit i: variable i free), each pass's data one
        # lookup (:meth:`_pass`); the violated variables are kept for the scaled fallback.
        f = list(full)
        mask = self._all_mask
        viol = []
        for x, (i, bit, lo, hi) in zip(full, self._vars, strict=True):
            if x < lo:
                f[i] = lo
                mask ^= bit
                viol.append(i)
            elif x > hi:
                f[i] = hi
                mask ^= bit
                viol.append(i)
        if viol and mask:
            passes = self._passes
            for _ in range(self.r - 1):
                fixed_cols, free_rows = passes.get(mask) or self._pass(mask)
                r1, r2, r3 = t1, t2, t3                 # the wrench left to the free ones
                for j, b1, b2, b3 in fixed_cols:
                    fj = f[j]
                    r1 -= b1 * fj
                    r2 -= b2 * fj
                    r3 -= b3 * fj
                over = False
                for i, bit, a, b, c, lo, hi in free_rows:
                    x = a * r1 + b * r2 + c * r3
                    if x < lo:
                        x, over = lo, True
                        mask ^= bit
                    elif x > hi:
                        x, over = hi, True
                        mask ^= bit
                    f[i] = x
                if not over or not mask:
                    break
        b1, b2, b3 = self._brows
        got = (sum(map(mul, b1, f)), sum(map(mul, b2, f)), sum(map(mul, b3, f)))
        exact = self._exact(t1, t2, t3, f, got)          # a residual left: solve exactly
        if exact is not f:
            f = exact
            got = (sum(map(mul, b1, f)), sum(map(mul, b2, f)), sum(map(mul, b3, f)))
        # the part the layout can produce: never reverse a DOF of it
        w1, w2, w3 = sum(map(mul, b1, full)), sum(map(mul, b2, full)), sum(map(mul, b3, full))
        tol = 1e-9 * (1.0 + max(abs(w1), abs(w2), abs(w3)))
        g1, g2, g3 = got
        if g1 * w1 < -tol or g2 * w2 < -tol or g3 * w3 < -tol:
            # the pseudo-inverse, scaled in: scale = min(1, bound / x) over the variables out
            # of bounds (the others give 1), then min(max(scale x, lo), hi). Only those can
            # leave their bounds: 0 < scale <= 1 and lo < 0 < hi, so |scale x| <= |x| for
            # the others (rounding is monotonic).
            scale = 1.0
            for i in viol:
                x = full[i]
                q = upper[i] / x if x > 0.0 else lower[i] / x
                if q < scale:
                    scale = q
            f = [scale * x for x in full]
            for i in viol:
                y, lo, hi = f[i], lower[i], upper[i]
                f[i] = lo if y < lo else (hi if y > hi else y)
        return f, True

    def _exact(self, t1: float, t2: float, t3: float, f: list[float],
               got: tuple[float, float, float] | None = None) -> list[float]:
        """``f`` (the very list) if it reproduces the wrench (``got``: B f, when the caller
        has it); otherwise the exact allocation of least weighted
        norm when the wrench is attainable (B f = tau, lower <= f <= upper has a solution),
        else ``f`` (the wrench lies outside the attainable set: saturation, as before).

        Attainability is decided first, cheaply, against the attainable set's half-spaces
        (:meth:`_halfspaces`), so an unattainable wrench (every step of a saturated run) costs
        a few dot products. An attainable one is solved by enumerating the active sets: each
        variable at its lower bound, at its upper bound or free, the free ones given the
        weighted pseudo-inverse of the wrench left to them. The minimum-norm solution f* is one
        of these candidates (its free variables lie strictly inside their bounds, so they are
        the minimum-norm solution on their own), and every exact candidate inside the bounds is
        feasible, so the exact candidate of least norm is f*: unique, whatever the order. The
        sets are sorted by the norm of their fixed part, which bounds the candidate's norm from
        below and ends the search early. 3^r sets: layouts of more than
        :attr:`EXACT_MAX_VARIABLES` force variables keep ``f``. A layout that cannot produce
        every DOF (B of rank < 3) is held to the part of the wrench it can produce, its
        projection on the range of B, which is what the pseudo-inverse reproduces."""
        hs = self._hs if self._hs is not None else self._halfspaces()
        if self._proj is not None:
            (a1, a2, a3), (c1, c2, c3), (d1, d2, d3) = self._proj
            t1, t2, t3 = (a1 * t1 + a2 * t2 + a3 * t3, c1 * t1 + c2 * t2 + c3 * t3,
                          d1 * t1 + d2 * t2 + d3 * t3)
        tol = 1e-9 * (1.0 + max(abs(t1), abs(t2), abs(t3)))
        if got is None:
            b1, b2, b3 = self._brows
            got = (sum(map(mul, b1, f)), sum(map(mul, b2, f)), sum(map(mul, b3, f)))
        g1, g2, g3 = got
        if abs(g1 - t1) <= tol and abs(g2 - t2) <= tol and abs(g3 - t3) <= tol:
            return f
        if self.r > self.EXACT_MAX_VARIABLES:
            return f
        for n1, n2, n3, lo, hi in hs:
            if not lo - tol <= n1 * t1 + n2 * t2 + n3 * t3 <= hi + tol:
                return f
        lower, upper, w, cols = self._lower, self._upper, self._w, self._cols
        best, best_n = f, math.inf
        for fixed_n, c1, c2, c3, fixed, rows in self._active_sets():
            if fixed_n >= best_n:
                break
            r1, r2, r3 = t1 - c1, t2 - c2, t3 - c3      # the wrench left to the free ones
            x, n = list(fixed), fixed_n
            for i, (a, b, c) in rows:
                v = a * r1 + b * r2 + c * r3
                if v < lower[i]:
                    if v < lower[i] - tol:
                        break
                    v = lower[i]
                elif v > upper[i]:
                    if v > upper[i] + tol:
                        break
                    v = upper[i]
                x[i] = v
                n += w[i] * v * v
            else:
                if n >= best_n:
                    continue
                e1, e2, e3 = t1, t2, t3
                for (a, b, c), v in zip(cols, x, strict=True):
                    e1 -= a * v
                    e2 -= b * v
                    e3 -= c * v
                if abs(e1) <= tol and abs(e2) <= tol and abs(e3) <= tol:
                    best, best_n = x, n
        return best

    #: the exact fallback enumerates 3^r active sets: up to 6561 (four rudder propellers)
    EXACT_MAX_VARIABLES = 8

    def prepare(self) -> None:
        """Build what allocation builds on first use (the free sets' pseudo-inverses, the
        attainable set's half-spaces, the active sets of the exact fallback: ≈ 4.5 ms for
        five force variables; every free set's redistribution pass, :meth:`_pass`), so that no
        step pays for it: in real time the first saturated step would take that long (the
        numbers are the same either way)."""
        self._full_rows = [row for _, row in self._rows(self._all)]
        self._halfspaces()
        if self.r <= self.EXACT_MAX_VARIABLES:
            self._active_sets()
        for free in list(self._prow):
            self._pass(sum(1 << i for i, x in enumerate(free) if x))

    def _halfspaces(self) -> list[tuple[float, float, float, float, float]]:
        """The attainable set {B f : lower <= f <= upper} (a zonotope) as half-space pairs
        (n, lo, hi): a tau in the range of B (dimension d) is attainable iff lo <= n . tau <= hi
        for every row. There the facet normals of a zonotope are the normals of its
        generators' pairs (d = 3) or of single generators (d = 2). Built once, with numpy,
        together with ``_proj``, the projection on the range of B when d < 3 (else None)."""
        if self._hs is None:
            half = (self.upper - self.lower) / 2.0
            centre = self.B @ ((self.upper + self.lower) / 2.0)
            gen = self.B * half[None, :]
            u, s, _ = np.linalg.svd(self.B)
            d = int(np.sum(s > 1e-12 * max(float(s.max(initial=0.0)), 1e-300)))
            rng = u[:, :d]
            g = rng.T @ gen
            normals = []
            if d == 3:
                for i in range(self.r):
                    for j in range(i + 1, self.r):
                        n = np.cross(g[:, i], g[:, j])
                        size = np.linalg.norm(g[:, i]) * np.linalg.norm(g[:, j])
                        if np.linalg.norm(n) > 1e-12 * size:
                            normals.append(n / np.linalg.norm(n))
            elif d == 2:
                for i in range(self.r):
                    n = np.array([-g[1, i], g[0, i]])
                    if np.linalg.norm(n) > 0.0:
                        normals.append(n / np.linalg.norm(n))
            elif d == 1:
                normals.append(np.ones(1))
            hs = []
            for n in normals:
                n3 = rng @ n
                m, h = float(n3 @ centre), float(np.abs(n3 @ gen).sum())
                hs.append((*n3.tolist(), m - h, m + h))
            self._proj = [tuple(row) for row in (rng @ rng.T).tolist()] if d < 3 else None
            self._hs = hs
        return self._hs

    def _active_sets(self) -> list[tuple[float, float, float, float, list[float],
                                         list[tuple[int, tuple[float, ...]]]]]:
        """(norm of the fixed part, its wrench, f with the fixed values, the free rows) for
        every active set, by the fixed part's norm (stable: ties keep itertools' order)."""
        if self._sets is None:
            sets = []
            for state in itertools.product((0, 1, 2), repeat=self.r):   # free, lower, upper
                x = [0.0] * self.r
                for j, s in enumerate(state):
                    if s:
                        x[j] = self._lower[j] if s == 1 else self._upper[j]
                c = [sum(map(mul, row, x)) for row in self._brows]
                n = sum(map(mul, self._w, [v * v for v in x]))
                free = tuple(s == 0 for s in state)
                sets.append((n, *c, x, self._rows(free) if any(free) else []))
            sets.sort(key=lambda t: t[0])
            self._sets = sets
        return self._sets


class ThrusterBank:
    """The thrusters' state: first-order lag and rate limit per force variable.

    The per-step work is written in plain floats (it runs at every sample of every vessel)."""

    def __init__(self, layout: ThrusterLayout, period_s: float) -> None:
        var = layout.variables()
        self.layout = layout
        self.allocator = Allocator(layout)
        self.allocator.prepare()
        self.h = period_s
        self.decay = [math.exp(-period_s / v[7]) for v in var]
        self.max_step = [v[8] * period_s for v in var]
        self.f = [0.0] * len(var)
        #: per force variable: (e^{-h/T}, rate h, its column of B), one flat tuple
        self._par = [(d, mx, *col) for d, mx, col in
                     zip(self.decay, self.max_step, self.allocator._cols, strict=True)]
        self.saturated_steps = 0
        self.steps = 0

    def step(self, tau_cmd: Any) -> tuple[np.ndarray, bool]:
        """Allocate the command, advance the thrusters one interval; returns the applied
        wrench [N, N, N m] held over that interval and whether allocation saturated."""
        t1, t2, t3 = (tau_cmd.tolist() if isinstance(tau_cmd, np.ndarray)
                      else (float(x) for x in tau_cmd))
        w, sat = self.step_floats(t1, t2, t3)
        return np.array(w), sat

    def step_floats(self, t1: float, t2: float, t3: float
                    ) -> tuple[tuple[float, float, float], bool]:
        """:meth:`step` in plain floats (it runs at every sample of every vessel): the lag,
        the rate limit and the wrench B f (summed from 0.0, left to right, as
        :meth:`wrench` does) in one pass."""
        cmd, sat = self.allocator.allocate_floats(t1, t2, t3)
        w1 = w2 = w3 = 0.0
        f: list[float] = []
        append = f.append
        for c, fi, (decay, mx, b1, b2, b3) in zip(cmd, self.f, self._par, strict=True):
            d = c + (fi - c) * decay - fi
            fi += mx if d > mx else (-mx if d < -mx else d)
            append(fi)
            w1 += b1 * fi
            w2 += b2 * fi
            w3 += b3 * fi
        self.f = f
        self.steps += 1
        self.saturated_steps += sat
        return (w1, w2, w3), sat

    def wrench(self) -> np.ndarray:
        """The wrench of the thrust reached [N, N, N m]: B f summed as :meth:`step_floats`
        sums it (written out, not ``sum()``, whose float sums are compensated from Python
        3.12 on)."""
        w1 = w2 = w3 = 0.0
        for fi, (_, _, b1, b2, b3) in zip(self.f, self._par, strict=True):
            w1 += b1 * fi
            w2 += b2 * fi
            w3 += b3 * fi
        return np.array((w1, w2, w3))


class ObserverInput(str, Enum):
    COMMANDED = 'commanded'              # the controller's wrench (as on a real vessel)
    APPLIED = 'applied'                  # what the thrusters produced (/<v>/applied_wrench)


@dataclass(frozen=True)
class ActuatorConfig:
    """The validated ``actuators:`` section."""

    vessels: tuple[str, ...]
    observer_input: ObserverInput = ObserverInput.COMMANDED
    warnings: tuple[str, ...] = ()

    def to_config(self) -> dict[str, Any]:
        return {'vessels': list(self.vessels), 'observer_input': self.observer_input.value}


#: DOFs a formation controller cannot do without (it steers and drives the vessel with them)
REQUIRED_DOFS = ('surge', 'yaw')


def actuators_from_config(cfg: Any, models: dict[str, Any],
                          fld: str = 'actuators') -> ActuatorConfig:
    """Validate ``actuators: {vessels: all | [names], observer_input: commanded | applied}``.

    Every named vessel's model must have ``thrusters``; a layout that cannot produce a DOF the
    controller commands gives a warning naming it (sway for the Otter), and an error for
    surge or yaw, without which the formation law cannot move the vessel.
    """
    cfg = as_mapping(cfg, fld)
    check_keys(cfg, fld, optional=('vessels', 'observer_input'))
    names = cfg.get('vessels', 'all')
    if names == 'all':
        names = list(models)
    if not isinstance(names, list) or not names:
        raise ConfigError(f'{fld}.vessels', "must be 'all' or a non-empty list of vessel names",
                          value=names)
    warnings = []
    for name in names:
        if name not in models:
            raise ConfigError(f'{fld}.vessels', f'unknown vessel; the scenario has '
                              f'{list(models)}', value=name)
        model = models[name]
        if model.thrusters is None:
            raise ConfigError(f'{fld}.vessels', f'the model of {name} ({model.name}) has no '
                              'thrusters (model files: thrusters:)', value=name)
        missing = model.thrusters.missing_dofs()
        hard = [d for d in missing if d in REQUIRED_DOFS]
        if hard:
            raise ConfigError(f'vessels.{name}.model.thrusters', f'the layout cannot produce '
                              f'{", ".join(hard)}, which the formation controller needs',
                              value=[t.name for t in model.thrusters.thrusters])
        if missing:
            warnings.append(f'vessels.{name}.model.thrusters: the layout cannot produce '
                            f'{", ".join(missing)}; the controller commands it, so that part '
                            'of the command is never applied')
    obs = as_str(cfg.get('observer_input', 'commanded'), f'{fld}.observer_input',
                 choices=[o.value for o in ObserverInput])
    return ActuatorConfig(tuple(str(n) for n in names), ObserverInput(obs), tuple(warnings))
