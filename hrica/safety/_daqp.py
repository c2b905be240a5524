r"""DAQP's C entry point ``daqp_quadprog`` called from compiled code (Numba), without Python.

:mod:`daqp`'s ``solve`` fills three C structs and calls ``daqp_quadprog(result, problem,
settings)`` of the C library linked into the extension module. :func:`quadprog` (a Numba
kernel) fills the same structs and calls the same function through its address, so a kernel
of :mod:`hrica.safety` solves its QPs without a round trip through Python: the same C code on
the same data and settings gives the same point, exit flag and iteration count bit for bit
(``tests/test_safety_qp.py`` compares both on random problems).

The struct layouts (DAQP ≥ 0.9: ``DAQPProblem`` n, m, ms, H, f, A, bupper, blower, sense,
break_points, nh, problem_type; ``DAQPResult`` x, lam, fval, soft_slack, exitflag, iter, ...)
are those of DAQP's ``types.h`` / ``api.h``; the settings are DAQP's own defaults
(``daqp_default_settings``) with ``primal_tol`` set, the first field, as ``daqp.solve`` gets
them from its keyword defaults. :func:`available` checks the layout once against
``daqp.solve`` on a small problem; without a match (another DAQP release) the compiled paths
are not used.
"""

from __future__ import annotations

import ctypes

import daqp
import numpy as np

try:  # the import probe: numba is optional
    import numba
except ImportError:  # pragma: no cover - exercised where numba is absent
    numba = None

__all__ = ["FUNCTION", "available", "quadprog", "settings"]

_LIB = ctypes.CDLL(daqp.__file__)
#: Address of ``daqp_quadprog`` in this process (an argument of :func:`quadprog`: a kernel
#: compiled with ``cache=True`` must not hold an address of another process).
FUNCTION = ctypes.cast(_LIB.daqp_quadprog, ctypes.c_void_p).value
_SETTINGS_BYTES = 512  # ≥ sizeof(DAQPSettings) of any release (136 bytes in 0.11)


def settings(primal_tol: float) -> np.ndarray:
    """A ``DAQPSettings`` buffer: DAQP's defaults with ``primal_tol`` (int64 words)."""
    buf = np.zeros(_SETTINGS_BYTES // 8, dtype=np.int64)
    _LIB.daqp_default_settings(ctypes.c_void_p(buf.ctypes.data))
    buf.view(np.float64)[0] = primal_tol
    return buf


if numba is not None:
    from llvmlite import ir
    from numba import types
    from numba.extending import intrinsic

    @intrinsic
    def _call(typingctx, fn, res, prob, sett):
        """fn(res, prob, sett) for a C function void(void*, void*, void*) at address fn."""

        def codegen(context, builder, signature, args):
            ptr = ir.IntType(8).as_pointer()
            fnty = ir.FunctionType(ir.VoidType(), [ptr, ptr, ptr])
            target = builder.inttoptr(args[0], fnty.as_pointer())
            builder.call(target, [builder.inttoptr(a, ptr) for a in args[1:]])
            return context.get_dummy_value()

        return types.void(types.int64, types.int64, types.int64, types.int64), codegen

    @numba.njit(cache=True)
    def quadprog(fn, sett, H, f, A, bupper, blower, sense, x, lam):  # pragma: no cover
        """``daqp.solve(H, f, A, bupper, blower, sense)`` into x (n,) and lam (m,): returns
        (exit flag, iterations). ``bupper``, ``blower`` (m,) hold the n simple bounds first;
        A (m − n, n) C-contiguous; ``fn`` = :data:`FUNCTION`, ``sett`` = :func:`settings`."""
        n = x.shape[0]
        m = bupper.shape[0]
        m_a = A.shape[0]
        prob = np.zeros(10, dtype=np.int64)
        prob[0] = n | (m << 32)
        prob[1] = m - m_a
        prob[2] = H.ctypes.data
        prob[3] = f.ctypes.data
        prob[4] = A.ctypes.data if m_a else 0
        if m:
            prob[5] = bupper.ctypes.data
            prob[6] = blower.ctypes.data
            prob[7] = sense.ctypes.data
        res = np.zeros(8, dtype=np.int64)
        res[0] = x.ctypes.data
        res[1] = lam.ctypes.data if m else 0
        _call(fn, res.ctypes.data, prob.ctypes.data, sett.ctypes.data)
        flag = res[4] & 0xFFFFFFFF
        if flag >= 0x80000000:
            flag -= 0x100000000
        return flag, (res[4] >> 32) & 0xFFFFFFFF

else:  # pragma: no cover
    quadprog = None

_CHECKED: list[bool] = []


def available() -> bool:
    """:func:`quadprog` exists (Numba) and gives ``daqp.solve``'s answer on a probe problem
    (the struct layouts match this DAQP release); checked once per process."""
    if not _CHECKED:
        ok = quadprog is not None
        if ok:
            H = np.diag([2.0, 1.0, 3.0])
            f = np.array([-1.0, 0.5, -2.0])
            A = np.array([[1.0, 1.0, 0.0], [0.0, -1.0, 1.0]])
            bu = np.array([0.3, 1.0, 0.5, 0.2, 0.1])
            bl = np.array([-0.3, -1.0, -0.5, -1e30, -1e30])
            sense = np.zeros(5, dtype=np.int32)
            x0, _, flag0, info = daqp.solve(H, f, A, bu, bl, sense, primal_tol=1e-9)
            x, lam = np.empty(3), np.empty(5)
            flag, it = quadprog(FUNCTION, settings(1e-9), H, f, A, bu, bl, sense, x, lam)
            ok = (flag, it) == (flag0, info["iterations"]) and np.array_equal(x, x0)
        _CHECKED.append(bool(ok))
    return _CHECKED[0]
