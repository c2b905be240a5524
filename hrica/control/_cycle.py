r"""The compiled control cycle of :class:`~hrica.control.AvoidanceController` (:mod:`hrica.fast`).

One :meth:`AvoidanceController.step <hrica.control.AvoidanceController.step>` is the
composition of four parts, each defined once: the link distances of
:class:`~hrica.avoidance.LinkDistanceCalculator` (with their compiled passes
:func:`~hrica.avoidance.primitive_pairs.primitive_pairs` and
:func:`~hrica.avoidance.cell_grid.grid_pairs`), the link field of
:class:`~hrica.avoidance.LinkPotentialField` (eqs 16–17, its compiled per-pair terms), the
end-effector repulsion of :class:`~hrica.avoidance.EndEffectorRepulsion` (eqs 18–21:
:func:`~hrica.avoidance.repulsion.magnitude_of`, :func:`~hrica.avoidance.repulsion.resultant`)
and the kinematic step (eqs 6–15, :func:`~hrica.control._kernels.step_kernel`). Called one by
one from Python, the glue between them — argument checks, the obstacle rows, result arrays,
one compiled call each — costs more than the mathematics. :class:`FusedCycle` runs the same
compiled functions in **one** compiled call per cycle (plus one per sensed octree), with the
obstacles packed into one preallocated array and every result written into one buffer, and
returns the same :class:`~hrica.control.AvoidanceStep` (equal to the composed path to rounding:
σ is summed in another order; tested).

Inside the kernel, besides those functions, only copies and two short formulas: the
end-effector frame's Jacobian from the world joint Jacobian ``data.J`` (LOCAL_WORLD_ALIGNED at
the frame origin p: J_v − p × J_ω, on the columns of the joints that move the frame, as
``pin.getFrameJacobian``; tested equal to it) and the end-effector normal
n_k = (p − p_O)/‖p − p_O‖ of :meth:`EndEffectorRepulsion.compute`.

What stays in Python per cycle (the hot path of ``bench peers``): the identity checks that the
parts, the state and the obstacles are those the kernel's arguments were made for (the
obstacles and the objects they hold compared by identity in C calls, the primitives' sizes
read, since a shape may be resized in place), the parts' public parameters read, the one
compiled call, and the result tuples built on views of its buffer. The kernel reads each
obstacle's placement, centroid and velocity at their own addresses (kept alive with the
obstacle's slot). The result buffer and its views are made once and written again only when
no one holds any of them any more (reference counts back to those they were made with), so a
loop that keeps the last step alternates between two buffers and allocates nothing.

Validation per cycle (the guarantee of issue #14): each obstacle's geometry sizes, placement,
centroid and velocity are read into its row and checked in the kernel (finite, sizes > 0);
a bad row runs :func:`~hrica.obstacle_checks.recheck_obstacles`, which raises
:class:`~hrica.exceptions.InvalidObstacleError` naming ``obstacles[k]``. Octrees keep their
node-count and threshold check; a geometry replaced by another object gets the full check.

It applies with :mod:`hrica.fast` on to the exact distances without the velocity-aware escape
and to the plain parts (the library's classes, not subclasses). Whatever its closed forms and
cell search do not cover — another shape in range, a contact (η ≤ 0), a link that is not a
capsule — makes it return ``None``, and the controller runs the composed path, which measures
those pairs with Coal (so the results are those of that path); a joint at a limit or a
singular decomposition runs the kinematic step's definition on the cycle's σ and f_r.
"""

from __future__ import annotations

import ctypes
import itertools
import math
import operator
import sys

import coal
import numpy as np

from .._validation import check_step_arguments
from ..avoidance import cell_grid
from ..avoidance import primitive_pairs as pairs_module
from ..avoidance.cell_grid import grid_pairs
from ..avoidance.ee_repulsion import EERepulsionResult, EndEffectorRepulsion
from ..avoidance.link_distances import _SKIP_MARGIN, LinkDistanceCalculator, LinkDistances
from ..avoidance.link_field import LinkFieldResult, LinkPotentialField, _field_terms
from ..avoidance.primitive_pairs import (
    BOX,
    CAPSULE,
    COAL,
    HIT,
    OTHER,
    SPHERE,
    primitive_extents,
    primitive_pairs,
)
from ..avoidance.repulsion import magnitude_of, resultant
from ..obstacle_checks import _octree_key, recheck_obstacles
from ..obstacles import Obstacle
from ..references.sample import ReferenceSample
from ._kernels import step_kernel
from .kinematic import ControlResult, KinematicController, _plain

__all__ = ["FusedCycle", "frame_jacobian"]

GRID = 4  # an octree of its own points with a cell grid (``OTHER`` in the pass's rows)
DONE, GRIDS, GENERAL, BAD_OBSTACLE, KINEMATIC = 0, 1, 2, 3, 4  # kernel outcomes

# per obstacle, copied each cycle in one call from views of its own memory (``live``): the
# placement's R column-major and t, the centroid, the velocity; and kept until they change
# (``meta``): the sizes, the box corners in its frame (2, 3), the kind, has a box
_LIVE = 18
_CEN, _VEL = 12, 15
_PAR, _BOX, _KIND = 0, 3, 9
_META = 11
_KINDS = {coal.Sphere: SPHERE, coal.Capsule: CAPSULE, coal.Box: BOX, coal.OcTree: GRID}


def _layout(n_l: int, n_o: int, n: int) -> tuple[tuple, tuple]:
    """(float fields, bool fields) of a cycle's result buffer, in memory order; consecutive
    fields that one compiled function writes as one array: (f_eta, f_pot, f_s) the (3, n_l,
    n_o) terms, (e_fi, e_fr) the (6,) resultant, k_* the kinematic buffer (4 n + 16,)."""
    pairs = (n_l, n_o)
    floats = (
        ("ld_dist", pairs), ("ld_pl", (*pairs, 3)), ("ld_po", (*pairs, 3)),
        ("ld_n", (*pairs, 3)), ("ld_grad", (*pairs, n)),
        ("f_eta", pairs), ("f_pot", pairs), ("f_s", pairs), ("sigma", (n,)),
        ("e_fi", (3,)), ("e_fr", (3,)), ("e_pe", (3,)), ("e_dist", (n_o,)),
        ("e_n", (n_o, 3)), ("e_dir", (n_o, 3)), ("e_mag", (n_o,)), ("e_po", (n_o, 3)),
        ("e_w", (n_o,)), ("e_closest", (1,)),
        ("k_w", (n,)), ("k_ut", (n,)), ("k_un", (n,)), ("k_u", (n,)), ("k_vc", (6,)),
        ("k_ep", (3,)), ("k_eq", (4,)), ("k_sc", (3,)),
    )  # fmt: skip
    bools = (
        ("ld_within", pairs), ("ld_contact", pairs), ("f_sat", pairs), ("f_contact", pairs),
        ("e_within", (n_o,)), ("e_contact", (n_o,)), ("k_clip", (n,)),
    )  # fmt: skip
    return floats, bools


_KEY = operator.attrgetter(
    "geometry", "placement", "centroid", "velocity", "bounds", "_checked", "label"
)
_RADIUS = operator.attrgetter("radius")
_RADIUS_HALF_LENGTH = operator.attrgetter("radius", "halfLength")
#: reference counts say when result memory can be written again (not in free-threaded builds)
_REFCOUNTS = getattr(sys, "_is_gil_enabled", lambda: True)()

#: The result fields in the order of the result tuples: LinkDistances' arrays (7), σ and the
#: field's (6), the end-effector repulsion's (11) and its closest index, the kinematic step's
#: (7), its scalars (scale, λ², σ_min) and the clipped joints.
_RESULT_FIELDS = (
    "ld_dist", "ld_within", "ld_contact", "ld_pl", "ld_po", "ld_n", "ld_grad",
    "sigma", "f_eta", "f_pot", "f_s", "f_sat", "f_contact",
    "e_fr", "e_fi", "e_pe", "e_dist", "e_within", "e_contact", "e_n", "e_dir", "e_mag",
    "e_po", "e_w", "e_closest",
    "k_u", "k_ut", "k_un", "k_vc", "k_ep", "k_eq", "k_w", "k_sc", "k_clip",
)  # fmt: skip


class _Buffers:
    """Everything of one obstacle count: the per-cycle rows, the pass's scratch, the result
    dtype and the offsets the kernel writes at."""

    def __init__(self, st: _Statics, n_o: int) -> None:
        n_l, n = st.n_l, st.n
        self.n_o = n_o
        self.live_flat = np.zeros(n_o * _LIVE)
        self.live = self.live_flat.reshape(n_o, _LIVE)
        self.meta = np.zeros((n_o, _META))
        self.slots: list = [None] * n_o  # what is known of the obstacle at each index
        self.views: list | None = None  # their memory, in the order of ``live``
        self.rows = np.zeros((n_o, 23))
        self.status = np.zeros((n_l, n_o), dtype=np.int8)
        self.out = np.zeros((n_l, n_o, 10 + n))
        self.status_e = np.zeros((1, n_o), dtype=np.int8)
        self.out_e = np.zeros((1, n_o, 10))
        floats, bools = _layout(n_l, n_o, n)
        names, formats, offsets, offs = [], [], [], []
        at = 0
        for name, shape in floats:
            names.append(name)
            formats.append((np.float64, shape))
            offsets.append(at)
            offs.append(at // 8)
            at += 8 * math.prod(shape)
        n_fb = at
        for name, shape in bools:
            names.append(name)
            formats.append((np.bool_, shape))
            offsets.append(at)
            offs.append(at - n_fb)
            at += math.prod(shape)
        self.nbytes = at + (-at) % 8
        self.dtype = np.dtype(
            {"names": names, "formats": formats, "offsets": offsets, "itemsize": self.nbytes}
        )
        self.offs = np.array([*offs, n_fb], dtype=np.int64)
        self.methods = np.full((n_l, n_o), "exact", dtype="<U7")
        self.labels: tuple = ()
        self.steady = False  # see remember()
        self.objs: list = []
        self.keys: list = []
        self.sizes: list = []
        self.spheres: list = []
        self.capsules: list = []
        self.boxes: list = []
        self.results: list[_Results] = []  # result sets that may be written again
        calc, kin = st.calc, st.kin
        # the compiled call's arguments after the per-cycle ones (θ, the reference, ``raw``)
        self.addr = np.zeros((n_o, 3), dtype=np.int64)
        self.args = (
            st.G, st.F, st.J, self.addr, self.live, self.meta, self.rows, self.status,
            self.out, st.Ge, self.status_e, self.out_e, calc._link_i, calc._link_f, st.Lie,
            st.Lfe, calc._support, st.noJ, kin._limits, st.P, st.SI, self.offs,
        )  # fmt: skip

    def remember(self, obstacles) -> None:
        """After a full pack: if every obstacle is a known primitive read in place, keep what
        identifies them (the obstacles, the objects they hold, their labels) so that the next
        cycles only compare identities and read the sizes (:meth:`read_sizes`)."""
        slots = self.slots
        self.steady = all(s.kind <= BOX and not s.volatile for s in slots)
        if not self.steady:
            return
        self.objs = list(obstacles)
        self.keys = list(itertools.chain.from_iterable(map(_KEY, obstacles)))
        self.spheres = [s.geometry for s in slots if s.kind == SPHERE]
        self.capsules = [s.geometry for s in slots if s.kind == CAPSULE]
        self.boxes = [s.geometry for s in slots if s.kind == BOX]
        self.sizes = self.read_sizes()

    def read_sizes(self) -> list:
        """The primitives' sizes now (a shape may be resized in place)."""
        sizes = list(map(_RADIUS, self.spheres))
        if self.capsules:
            sizes += map(_RADIUS_HALF_LENGTH, self.capsules)
        if self.boxes:
            sizes += [g.halfSide.tolist() for g in self.boxes]
        return sizes

    def result_set(self) -> _Results:
        """A result buffer with its views that no one outside holds any more, or a new one."""
        for r in self.results:
            if r.free():
                return r
        r = _Results(self)
        self.results.append(r)
        if len(self.results) > 2:
            del self.results[0]
        return r


class _Results:
    """One cycle's result memory: the buffer ``raw`` and its views in the order of
    :data:`_RESULT_FIELDS`.

    The arrays of a cycle's results belong to the caller. They are written again only when
    no one else holds any of them or a view into their memory: every view's and the buffer's
    reference count is back to what it was when they were made (CPython's count; with a
    free-threaded interpreter every cycle gets new arrays)."""

    __slots__ = ("counts", "raw", "rec", "views")

    def __init__(self, b: _Buffers) -> None:
        self.raw = np.empty(b.nbytes, dtype=np.uint8)
        self.rec = np.ndarray((), b.dtype, self.raw)
        self.views = list(map(self.rec.__getitem__, _RESULT_FIELDS))
        self.counts = self._counts() if _REFCOUNTS else None

    def _counts(self) -> tuple:
        return (sys.getrefcount(self.raw), sys.getrefcount(self.rec),
                list(map(sys.getrefcount, self.views)))  # fmt: skip

    def free(self) -> bool:
        return self.counts is not None and self._counts() == self.counts


class _Statics:
    """The per-robot inputs of the kernel, made once per state and parts (``key``), with the
    static arguments of the compiled call in the order :func:`_fused` takes them."""

    def __init__(self, ctrl, calc, state) -> None:
        rep = ctrl.repulsion
        self.field, self.rep, self.kin, self.state, self.calc = (
            ctrl.field, rep, ctrl.kinematic, state, calc,
        )  # fmt: skip
        self.G = calc._placement_view(state)
        self.F = pairs_module.placement_view(state.data.oMf)
        self.J = state.data.J
        self.keep = (state.collision_data, state.data)  # the views' owners
        self.collision_data, self.data = state.collision_data, state.data
        fid = state.ee_frame_id
        joint = int(state.model.frames[fid].parentJoint)
        self.SI = np.array([fid, joint], dtype=np.int64)
        self.Ge = rep._G.copy()
        self.Lie, self.Lfe, self.noJ = rep._link_i, rep._link_f, rep._no_J
        self.no_prev_e = rep._no_prev
        self.n_l = len(calc.links)
        self.n = state.robot.nq
        self.buffers: _Buffers | None = None
        self.P = np.zeros(17)
        self.params: tuple = ()
        self.ok = (
            self.G is not None
            and self.F is not None
            and self.n_l > 0
            and state.robot.nq == state.model.nv
            and type(self.J) is np.ndarray
            and self.J.shape == (6, state.model.nv)
        )

    def current(self, ctrl, state) -> bool:
        """The statics still describe this controller's parts and this state."""
        field = ctrl.field
        return (
            field is self.field
            and ctrl.repulsion is self.rep
            and ctrl.kinematic is self.kin
            and state is self.state
            and field._calc is self.calc
            and state.collision_data is self.collision_data
            and state.data is self.data
        )

    def buffers_for(self, n_o: int) -> _Buffers:
        b = self.buffers
        if b is None or b.n_o != n_o:
            b = self.buffers = _Buffers(self, n_o)
        return b


def frame_jacobian(J, t, support_row, out) -> None:
    """The LOCAL_WORLD_ALIGNED Jacobian (6, n) of a frame at position t (3,) [m] from the world
    joint Jacobian ``data.J`` (6, nv): [J_v − t × J_ω; J_ω] on the columns where
    ``support_row`` (nv,) is non-zero (the joints that move the frame), zeros elsewhere — as
    ``pin.getFrameJacobian(model, data, frame, LOCAL_WORLD_ALIGNED)`` (tested equal)."""
    t0, t1, t2 = t[0], t[1], t[2]
    for c in range(out.shape[1]):
        if support_row[c] != 0.0:
            w0, w1, w2 = J[3, c], J[4, c], J[5, c]
            out[0, c] = J[0, c] - (t1 * w2 - t2 * w1)
            out[1, c] = J[1, c] - (t2 * w0 - t0 * w2)
            out[2, c] = J[2, c] - (t0 * w1 - t1 * w0)
            out[3, c], out[4, c], out[5, c] = w0, w1, w2
        else:
            for r in range(6):
                out[r, c] = 0.0


def _rows(live, meta, R) -> int:
    """The pass's rows (``ObstacleRows`` layout) from the packed obstacles, after checking
    them: the index of the first bad obstacle (a non-finite placement, centroid, velocity,
    size or box, a size ≤ 0), or −1. Known primitives get the box of their sizes."""
    for k in range(live.shape[0]):
        kind = int(meta[k, _KIND])
        boxed = meta[k, _KIND + 1] != 0.0
        ok = True
        for c in range(_LIVE):
            ok = ok and math.isfinite(live[k, c])
        p0, p1, p2 = meta[k, _PAR], meta[k, _PAR + 1], meta[k, _PAR + 2]
        if kind == SPHERE:
            ok = ok and 0.0 < p0 < math.inf
        elif kind == CAPSULE:
            ok = ok and 0.0 < p0 < math.inf and 0.0 <= p1 < math.inf
        elif kind == BOX:
            ok = ok and 0.0 < p0 < math.inf and 0.0 < p1 < math.inf and 0.0 < p2 < math.inf
        elif boxed:
            for c in range(_BOX, _KIND):
                ok = ok and math.isfinite(meta[k, c])
        if not ok:
            return k
        R[k, 0] = float(kind) if kind <= BOX else float(OTHER)
        for r in range(3):  # the pose (3, 4) row-major from R column-major and t
            for c in range(3):
                R[k, 2 + 4 * r + c] = live[k, 3 * c + r]
            R[k, 5 + 4 * r] = live[k, 9 + r]
        R[k, 14], R[k, 15], R[k, 16] = p0, p1, p2
        if kind == SPHERE or kind == CAPSULE or kind == BOX:  # the box of the sizes now
            e0, e1, e2 = primitive_extents(kind, (p0, p1, p2))
            R[k, 1] = 1.0
            R[k, 17], R[k, 18], R[k, 19] = -e0, -e1, -e2
            R[k, 20], R[k, 21], R[k, 22] = e0, e1, e2
        elif boxed:
            R[k, 1] = 1.0
            for c in range(6):
                R[k, 17 + c] = meta[k, _BOX + c]
        else:
            R[k, 1] = 0.0
    return -1


def _fused(stage, q, p_d, pdot_d, q_d, omega_d, raw, G, F, J, addr, live, meta, R, status, out,
           Ge, status_e, out_e, Li, Lf, Lie, Lfe, support, noJ, limits, P, SI, offs):  # fmt: skip
    """Stage 0: the rows and both passes (links, end-effector point), then — unless a sensed
    octree has pairs left for its cell search (``GRIDS``) — :func:`_finish`. Stage 1 (after
    the cell searches): :func:`_finish`. ``GENERAL``: a pair needs Coal; ``BAD_OBSTACLE``:
    a row failed its check."""
    n_l = Li.shape[0]
    n_o = live.shape[0]
    if stage == 0:
        _gather(addr, live)  # noqa: F821 (compiled only: _compiled_gather)
        if _rows(live, meta, R) >= 0:
            return BAD_OBSTACLE
        n_coal = primitive_pairs(G, Li, Lf, R, P[0], P[1], J, support, status, out)
        fid = SI[0]
        Ge[0, 9], Ge[0, 10], Ge[0, 11] = F[fid, 9], F[fid, 10], F[fid, 11]
        n_coal += primitive_pairs(Ge, Lie, Lfe, R, P[2], P[3], noJ, noJ, status_e, out_e)
        if n_coal:
            grids = False
            for k in range(n_o):
                cells = int(meta[k, _KIND]) == GRID
                left = status_e[0, k] == COAL
                for i in range(n_l):
                    if status[i, k] == COAL:
                        if Lf[i, 3] == 0.0:
                            return GENERAL
                        left = True
                if left:
                    if not cells:
                        return GENERAL
                    grids = True
            if grids:
                return GRIDS
    else:
        for k in range(n_o):
            if status_e[0, k] == COAL:
                return GENERAL
            for i in range(n_l):
                if status[i, k] == COAL:
                    return GENERAL
    return _finish(F, J, q, p_d, pdot_d, q_d, omega_d, status, out, status_e, out_e, support,
                   limits, P, SI, offs, raw)  # fmt: skip


def _finish(F, J, q, p_d, pdot_d, q_d, omega_d, status, out, status_e, out_e, support, limits,
            P, SI, offs, raw):  # fmt: skip
    """The results of a cycle whose pairs are all measured: the link distances, the field
    terms and σ (eq 16), the end-effector terms and f_r (eqs 18–21), the kinematic step
    (eqs 6–15), written into ``raw`` at ``offs`` (the layout of :func:`_layout`)."""
    n_l, n_o = status.shape
    n = q.shape[0]
    npairs = n_l * n_o
    n_fb = offs[offs.shape[0] - 1]
    f = raw[:n_fb].view(np.float64)
    bb = raw[n_fb:].view(np.bool_)
    dist = f[offs[0] : offs[0] + npairs].reshape((n_l, n_o))
    pl = f[offs[1] : offs[1] + 3 * npairs].reshape((n_l, n_o, 3))
    po = f[offs[2] : offs[2] + 3 * npairs].reshape((n_l, n_o, 3))
    nrm = f[offs[3] : offs[3] + 3 * npairs].reshape((n_l, n_o, 3))
    grad = f[offs[4] : offs[4] + n * npairs].reshape((n_l, n_o, n))
    terms = f[offs[5] : offs[5] + 3 * npairs].reshape((3, n_l, n_o))
    sigma = f[offs[8] : offs[8] + n]
    e_f = f[offs[9] : offs[9] + 6]
    e_pe = f[offs[11] : offs[11] + 3]
    e_dist = f[offs[12] : offs[12] + n_o]
    e_n = f[offs[13] : offs[13] + 3 * n_o].reshape((n_o, 3))
    e_dir = f[offs[14] : offs[14] + 3 * n_o].reshape((n_o, 3))
    e_mag = f[offs[15] : offs[15] + n_o]
    e_po = f[offs[16] : offs[16] + 3 * n_o].reshape((n_o, 3))
    e_w = f[offs[17] : offs[17] + n_o]
    kbuf = f[offs[19] : offs[19] + 4 * n + 16]
    b0 = 27  # the first bool field
    within = bb[offs[b0] : offs[b0] + npairs].reshape((n_l, n_o))
    contact = bb[offs[b0 + 1] : offs[b0 + 1] + npairs].reshape((n_l, n_o))
    sat = bb[offs[b0 + 2] : offs[b0 + 2] + npairs].reshape((n_l, n_o))
    f_contact = bb[offs[b0 + 3] : offs[b0 + 3] + npairs].reshape((n_l, n_o))
    e_within = bb[offs[b0 + 4] : offs[b0 + 4] + n_o]
    e_contact = bb[offs[b0 + 5] : offs[b0 + 5] + n_o]
    clipped = bb[offs[b0 + 6] : offs[b0 + 6] + n]
    # the link distances (LinkDistances)
    for i in range(n_l):
        for k in range(n_o):
            dist[i, k] = out[i, k, 0]
            for j in range(3):
                pl[i, k, j] = out[i, k, 1 + j]
                po[i, k, j] = out[i, k, 4 + j]
                nrm[i, k, j] = out[i, k, 7 + j]
            for c in range(n):
                grad[i, k, c] = out[i, k, 10 + c]
            w = status[i, k] == HIT
            within[i, k] = w
            contact[i, k] = w and out[i, k, 0] <= 0.0
            f_contact[i, k] = contact[i, k]
    # the field terms and σ = Σ_k Σ_L s ∇η (eq 16)
    if _field_terms(dist, within, P[5], P[6], P[7], terms, sat):
        return GENERAL  # a non-finite η in range: the composed path raises
    for c in range(n):
        sigma[c] = 0.0
    for i in range(n_l):
        for k in range(n_o):
            if within[i, k]:
                s = terms[2, i, k]
                for c in range(n):
                    sigma[c] += s * grad[i, k, c]
    # the end-effector terms: η_k, n_k = (p − p_O)/‖p − p_O‖, v_mag(η_k) (eqs 18–19)
    fid = SI[0]
    pe0, pe1, pe2 = F[fid, 9], F[fid, 10], F[fid, 11]
    e_pe[0], e_pe[1], e_pe[2] = pe0, pe1, pe2
    for k in range(n_o):
        e_dist[k] = P[3]
        e_within[k] = False
        e_contact[k] = False
        e_mag[k] = 0.0
        e_w[k] = 0.0
        for j in range(3):
            e_n[k, j] = 0.0
            e_dir[k, j] = 0.0
            e_po[k, j] = 0.0
        if status_e[0, k] != HIT:
            continue
        d = out_e[0, k, 0]
        o0, o1, o2 = out_e[0, k, 4], out_e[0, k, 5], out_e[0, k, 6]
        v0, v1, v2 = pe0 - o0, pe1 - o1, pe2 - o2
        nv = math.sqrt(v0 * v0 + v1 * v1 + v2 * v2)
        if not (d > 0.0 and nv >= 1e-9):
            return GENERAL  # a contact: the composed path's contact normal
        e_n[k, 0], e_n[k, 1], e_n[k, 2] = v0 / nv, v1 / nv, v2 / nv
        e_dir[k, 0], e_dir[k, 1], e_dir[k, 2] = e_n[k, 0], e_n[k, 1], e_n[k, 2]
        e_po[k, 0], e_po[k, 1], e_po[k, 2] = o0, o1, o2
        e_dist[k] = d
        e_within[k] = True
        e_mag[k] = magnitude_of(d, P[8], P[9], P[10])
    f[offs[18]] = resultant(e_within, e_dist, e_dir, e_mag, e_f)  # eqs 20–21
    # the kinematic step (eqs 6–15) with σ and f_r
    acc = 0.0
    for c in range(n):
        acc += sigma[c] * sigma[c]
    if not math.isfinite(acc):
        return KINEMATIC  # the definition checks σ
    Jf = np.empty((6, n))
    frame_jacobian(J, e_pe, support[SI[1]], Jf)
    H = np.zeros((4, 4))
    for r in range(3):
        for c in range(3):
            H[r, c] = F[fid, 3 * c + r]
        H[r, 3] = F[fid, 9 + r]
    H[3, 3] = 1.0
    ref = (p_d, pdot_d, q_d, omega_d)
    if step_kernel(Jf, q, H, ref, e_f[3:6], sigma, limits, P[11:17], kbuf, clipped):
        return KINEMATIC
    return DONE


def _grids(G, Li, Lf, k, occ, k0, res, bricks, boxes, P, prev, status, out, J, support, Ge,
           Lie, Lfe, prev_e, status_e, out_e, noJ):  # fmt: skip
    """The cell search of obstacle k for the links and for the end-effector point."""
    grid_pairs(G, Li, Lf, k, occ, k0, res, bricks, boxes, P[1], prev, status, out, J, support)
    grid_pairs(Ge, Lie, Lfe, k, occ, k0, res, bricks, boxes, P[3], prev_e, status_e, out_e,
                 noJ, noJ)  # fmt: skip


_compiled: list = []


def _kernels_compiled() -> tuple:
    """(fused, grids), compiled with the compiled parts they call (on first use)."""
    if not _compiled:
        import numba

        from ..avoidance import link_field

        jit = numba.njit(cache=True)
        g = dict(globals())  # the same source, calling the compiled parts
        g.update(
            primitive_pairs=pairs_module.compiled(),
            grid_pairs=cell_grid._compiled()[1],
            _field_terms=link_field._compiled_field_terms(),
            magnitude_of=jit(magnitude_of),
            resultant=jit(resultant),
            frame_jacobian=jit(frame_jacobian),
            primitive_extents=jit(primitive_extents),
        )
        g["_gather"] = _compiled_gather()
        g["_rows"] = jit(type(_rows)(_rows.__code__, g, "_rows"))
        g["_finish"] = jit(type(_finish)(_finish.__code__, g, "_finish"))
        _compiled.append(jit(type(_fused)(_fused.__code__, g, "_fused")))
        _compiled.append(jit(type(_grids)(_grids.__code__, g, "_grids")))
    return _compiled[0], _compiled[1]


def _compiled_gather():
    """``_gather(addr, live)`` of :func:`_fused`: each obstacle's live row from its own memory,
    at ``addr[k]`` (the addresses of its placement's R column-major and t (12,), its centroid
    (3,) and its velocity (3,)), copied into ``live[k]`` (18,), read as float64 pointers."""
    import numba
    from numba import types
    from numba.extending import intrinsic

    @intrinsic
    def f8_pointer(typingctx, address):
        def codegen(context, builder, signature, args):
            return builder.inttoptr(args[0], context.get_value_type(types.CPointer(types.float64)))

        return types.CPointer(types.float64)(types.int64), codegen

    @numba.njit(cache=True)
    def gather(addr, live):  # pragma: no cover - compiled
        for k in range(addr.shape[0]):
            at = 0
            for j in range(3):
                size = 12 if j == 0 else 3
                mem = numba.carray(f8_pointer(addr[k, j]), size)
                for c in range(size):
                    live[k, at + c] = mem[c]
                at += size

    return gather


def _parts_plain(ctrl) -> bool:
    """The controller's parts are the library's own, in the configuration the kernel runs."""
    field, rep, kin = ctrl.field, ctrl.repulsion, ctrl.kinematic
    return (
        type(field) is LinkPotentialField
        and field.distance == "exact"
        and type(rep) is EndEffectorRepulsion
        and not rep.velocity_aware
        and type(kin) is KinematicController
        and kin._compilable
    )


class _Slot:
    """What the compiled cycle keeps of the obstacle at one index (see ``FusedCycle._pack``)."""

    __slots__ = (
        "bounds", "centroid", "geometry", "kind", "obs", "placement", "rec", "size", "velocity",
        "views", "volatile",
    )  # fmt: skip


def _se3_view(M) -> np.ndarray | None:
    """A (12,) view of a ``pin.SE3``'s own memory, R column-major then t (what
    ``M.rotation`` / ``M.translation`` reference), or ``None`` if it is not laid out so. The
    caller keeps ``M`` alive while it uses the view."""
    try:
        R, t = M.rotation, M.translation
        a = R.__array_interface__["data"][0]
        same = M.rotation.__array_interface__["data"][0] == a  # a view, not a copy (R alive)
    except Exception:  # pragma: no cover - another binding
        return None
    if not (same and R.flags.f_contiguous and t.__array_interface__["data"][0] - a == 72):
        return None
    view = np.frombuffer((ctypes.c_double * 12).from_address(a), dtype=np.float64)
    if not (np.array_equal(view[:9].reshape(3, 3, order="F"), R) and np.array_equal(view[9:], t)):
        return None  # pragma: no cover - layout differs
    return view


def _vector(v) -> tuple[np.ndarray, bool]:
    """``v`` itself if it is a C-contiguous float64 (3,) array (read in place), else a (3,)
    copy (True): a list, another dtype. Raises ValueError/TypeError for anything else."""
    if type(v) is np.ndarray and v.dtype == np.float64 and v.shape == (3,):
        if v.flags.c_contiguous:
            return v, False
    a = np.array(v, dtype=np.float64)
    if a.shape != (3,):
        raise ValueError("not a vector (3,)")
    return a, True


class FusedCycle:
    """The compiled cycle of one :class:`~hrica.control.AvoidanceController` (module
    docstring). :meth:`step` returns the parts of an ``AvoidanceStep`` or ``None`` (then the
    controller runs its composed path)."""

    def __init__(self) -> None:
        self._statics: _Statics | None = None

    def _setup(self, ctrl, state) -> _Statics | None:
        """The statics of this controller and state, or ``None`` (the composed path) when the
        parts are not the library's own or the state's memory is not laid out for views."""
        self._statics = None
        if not (state.robot is ctrl.robot and _parts_plain(ctrl)):
            return None
        calc = ctrl.field.calculator(state)
        if type(calc) is not LinkDistanceCalculator:
            return None
        st = _Statics(ctrl, calc, state)
        if not st.ok:
            return None
        self._statics = st
        return st

    def step(self, ctrl, state, reference, obstacles):
        """One cycle: ``(u, ControlResult, LinkFieldResult, EERepulsionResult)`` or ``None``.

        Raises:
            ArgumentTypeError, InvalidParameterError: as ``check_step_arguments``.
            InvalidObstacleError: an obstacle that is no longer measurable (which one, why).
        """
        st = self._statics
        if st is None or not st.current(ctrl, state):
            check_step_arguments(ctrl.robot, state, reference)
            st = self._setup(ctrl, state)
            if st is None:
                return None
        elif type(reference) is not ReferenceSample:  # the state is the one checked before
            check_step_arguments(ctrl.robot, state, reference)
        if not ((type(obstacles) is list or type(obstacles) is tuple) and _plain(reference, None)):
            return None
        field, rep, kin, calc = st.field, st.rep, st.kin, st.calc
        if (
            field.distance != "exact"
            or rep.velocity_aware
            or "compute" in calc.__dict__
            or "compute" in field.__dict__
            or "compute" in rep.__dict__
            or "step" in kin.__dict__
        ):
            return None  # a part reconfigured or patched on the instance: the composed path
        b = st.buffers
        if b is None or b.n_o != len(obstacles):
            b = st.buffers_for(len(obstacles))
        grids = self._pack(obstacles, b)
        if grids is None:
            return None
        lim = calc.eta_lim
        skip = lim + _SKIP_MARGIN
        skip_e = rep.rho_bar + rep.ee_radius + _SKIP_MARGIN
        params = (
            skip * skip, lim, skip_e * skip_e, rep.rho_bar, rep.ee_radius,
            field.k, field.eta_lim, field.eta_min, rep.v_max, rep.rho, rep.b,
            kin.kp, kin.ko, kin.dt, kin.alpha, kin.epsilon, kin.lambda_max,
        )  # fmt: skip
        if params != st.params:  # the parts' parameters are public: read every cycle
            st.P[:] = st.params = params
        fused = (_compiled or _kernels_compiled())[0]
        out = b.result_set()
        raw = out.raw
        q = state.q
        p_d, pdot_d, q_d, omega_d = reference
        code = fused(0, q, p_d, pdot_d, q_d, omega_d, raw, *b.args)
        if code:
            if code == GRIDS:
                self._grid_pass(_compiled[1], calc, rep, st, b, grids, st.P)
                code = fused(1, q, p_d, pdot_d, q_d, omega_d, raw, *b.args)
            if code == GENERAL:
                return None
            if code == BAD_OBSTACLE:
                recheck_obstacles(obstacles)  # raises, naming obstacles[k]
                return None
        v = out.views
        dist = tuple.__new__(
            LinkDistances, (calc.links, calc.skipped, b.labels, lim, *v[0:7], b.methods.copy())
        )
        sigma = v[7]
        fres = tuple.__new__(LinkFieldResult, (sigma, dist, *v[8:13]))
        e_fr, e_within, e_po = v[13], v[17], v[22]
        rres = tuple.__new__(EERepulsionResult, (*v[13:24], int(v[24][0])))
        if grids:
            self._ee_warm(rep, grids, e_within, e_po)
        if calc._warm:
            calc._warm = {}
        if code == KINEMATIC:
            res = kin.step_reference(state, reference, sigma, e_fr)
            return res.u, res, fres, rres
        scale, damping, sigma_min = v[32].tolist()
        u = v[25]
        res = tuple.__new__(ControlResult, (*v[25:32], scale, v[33], damping, sigma_min))
        return u, res, fres, rres

    def _pack(self, obstacles, b: _Buffers):
        """Read every obstacle into its rows; returns the sensed octrees with a cell grid as
        ``[(k, grid, geometry)]``, or ``None`` for the composed path (``b.labels``: the
        obstacles' labels).

        Each obstacle's placement, centroid and velocity are read through views of their own
        memory (kept per obstacle while it holds the same objects), all in one copy; its sizes
        are read from the geometry every cycle. An obstacle that is new, holds other objects,
        or whose geometry was replaced or (octree) changed, is checked again — in full, by
        :func:`~hrica.obstacle_checks.recheck_obstacles`, if anything is wrong (it raises).
        """
        if b.steady:  # the same obstacles holding the same objects as last cycle: sizes only
            try:
                keys = list(map(_KEY, obstacles))
            except AttributeError:
                keys = None
            if (
                keys is not None
                and all(map(operator.is_, obstacles, b.objs))
                and all(map(operator.is_, itertools.chain.from_iterable(keys), b.keys))
                and b.read_sizes() == b.sizes
            ):
                return []
        b.steady = False
        slots = b.slots
        meta = b.meta
        grids = []
        labels = []
        for k, o in enumerate(obstacles):
            s = slots[k]
            if (
                s is None
                or s.obs is not o
                or s.volatile
                or o.geometry is not s.geometry
                or o.placement is not s.placement
                or o.centroid is not s.centroid
                or o.velocity is not s.velocity
                or o.bounds is not s.bounds
                or o.__dict__.get("_checked") is not s.rec
            ):
                s = self._refresh(k, o, obstacles, b)
                if s is None:
                    return None
            labels.append(o.label)
            kind = s.kind
            if kind == SPHERE:
                size = s.geometry.radius
                if size != s.size:
                    meta[k, _PAR] = s.size = size
            elif kind == CAPSULE:
                g = s.geometry
                size = (g.radius, g.halfLength)
                if size != s.size:
                    meta[k, _PAR : _PAR + 2] = s.size = size
            elif kind == BOX:
                size = tuple(s.geometry.halfSide.tolist())
                if size != s.size:
                    meta[k, _PAR : _PAR + 3] = s.size = size
            else:
                g, rec = s.geometry, s.rec
                if rec.check(g) is not None or (
                    rec.octree_key is not None and _octree_key(g) != rec.octree_key
                ):
                    recheck_obstacles(obstacles)  # raises with what changed
                    return None
                if kind == GRID:
                    grid = cell_grid.cell_grid(o)
                    meta[k, _KIND] = OTHER if grid is None else GRID
                    if grid is not None:
                        grids.append((k, grid, g))
        b.labels = tuple(labels)
        if b.views is None:
            b.views = [v for s in slots for v in s.views]  # kept: the memory the kernel reads
            b.addr[...] = np.array(
                [v.__array_interface__["data"][0] for v in b.views], dtype=np.int64
            ).reshape(b.addr.shape)
        b.remember(obstacles)
        return grids

    @staticmethod
    def _refresh(k: int, o, obstacles, b: _Buffers):
        """The slot of obstacle ``o`` at ``obstacles[k]``: its objects, the views of their
        memory (copies where there is no view) and its kind and box; ``None`` for the
        composed path. Raises (by the full check) for an obstacle that is not measurable."""
        try:
            if type(o) is not Obstacle:
                recheck_obstacles(obstacles)  # raises for a non-obstacle
                return None  # a subclass: the composed path
            g = o.geometry
            rec = o.__dict__.get("_checked")
            if rec is None or rec.geometry is not g:
                recheck_obstacles(obstacles)  # the full check of a new geometry
                rec = o.__dict__["_checked"]
            M = o.placement
            view = _se3_view(M)
            volatile = view is None
            if volatile:  # R column-major and t, copied (an SE3 of another kind)
                H = M.homogeneous
                view = np.concatenate((H[:3, :3].ravel(order="F"), H[:3, 3]))
            cen, copied_c = _vector(o.centroid)
            vel, copied_v = _vector(o.velocity)
        except (AttributeError, TypeError, ValueError):
            recheck_obstacles(obstacles)  # a placement or vector of the wrong kind: raises
            return None
        kind = _KINDS.get(type(g), OTHER)
        bounds = o.bounds
        meta = b.meta
        if bounds is not None:
            meta[k, _BOX:_KIND] = np.asarray(bounds, dtype=np.float64).reshape(6)
        meta[k, _KIND] = kind
        meta[k, _KIND + 1] = 0.0 if bounds is None and kind > BOX else 1.0
        s = _Slot()
        s.obs, s.geometry, s.placement, s.rec = o, g, M, rec
        s.centroid, s.velocity, s.bounds = o.centroid, o.velocity, bounds
        s.kind, s.size, s.views = kind, None, (view, cen, vel)
        s.volatile = volatile or copied_c or copied_v
        b.slots[k] = s
        b.views = None
        return s

    @staticmethod
    def _grid_pass(grid_kernel, calc, rep, st: _Statics, b: _Buffers, grids, P) -> None:
        """The cell searches between the two stages, with the warm starts of the composed
        path (the calculator's witness per octree, the end effector's last witness)."""
        prev_of = {}
        for k, grid, geom in grids:
            entry = calc._grid_prev.get(id(geom))
            if entry is None or entry[0] is not geom:
                entry = (geom, calc._no_prev.copy())
            prev_of[id(geom)] = entry
            prev_e = st.no_prev_e.copy()
            warm = rep._warm.get(id(geom))
            if warm is not None and warm[0] is geom:
                prev_e[0] = warm[1]
            grid_kernel(
                st.G, calc._link_i, calc._link_f, k, grid.occ, grid.k0, grid.res, grid.bricks,
                grid.boxes, P, entry[1], b.status, b.out, st.J, calc._support, st.Ge, st.Lie,
                st.Lfe, prev_e, b.status_e, b.out_e, st.noJ,
            )  # fmt: skip
        calc._grid_prev = prev_of

    @staticmethod
    def _ee_warm(rep, grids, e_within, e_po) -> None:
        """The end effector's warm start for the next cycle: the witness of each octree in
        range (as the composed path keeps it)."""
        warm = {}
        for k, _, geom in grids:
            if e_within[k]:
                warm[id(geom)] = (geom, e_po[k].tolist())
        rep._warm = warm
