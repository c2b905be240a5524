r"""A client wire connection that converts a value only when it is read, and only if it is new.

Robot Raconteur's Python ``Wire.Connect()`` installs a callback that, for *every* value the
service sends, converts the whole structure into Python objects on one of Robot Raconteur's
threads, with the GIL held, to fire ``WireValueChanged`` — whether or not anyone listens. For
the standard ``RobotState`` at 500 Hz that is 500 conversions a second of ≈ 100–400 µs each
(measured on the 2-core machine, issue #16: 912 conversions, 354 ms of GIL time in 2 s), all of
them competing with the control loop for the GIL and, with the loop pinned to one CPU, for
that CPU. :class:`LatestValueWire` connects the same wire with a callback that does nothing
but report a closed connection, and :meth:`~LatestValueWire.latest` converts the newest value
only when its timestamp differs from the last one read (≈ 20 µs to find out that there is
nothing new, instead of a conversion).

Converting a whole ``RobotState`` (14 members, named arrays among them) still took ≈ 240 µs
of the control cycle, with the GIL held; the loop needs 7 of them.
:meth:`~LatestValueWire.latest_fields` converts only the members named (≈ 60 µs).
"""

from __future__ import annotations

from typing import Any

from .backend import require_robotraconteur

__all__ = ["LatestValueWire"]

_DIRECTOR: type | None = None


def _director_class() -> type:
    """The no-op ``WrappedWireConnectionDirector`` subclass (defined once RR is imported)."""
    global _DIRECTOR
    if _DIRECTOR is None:
        from RobotRaconteur import RobotRaconteurPython as RRP

        class _ClosedOnly(RRP.WrappedWireConnectionDirector):
            def __init__(self, connection: Any, on_closed: Any) -> None:
                super().__init__()
                self._connection, self._on_closed = connection, on_closed

            def WireValueChanged(self, value: Any, time: Any) -> None:
                pass  # the value is converted when read (LatestValueWire.latest), if at all

            def WireConnectionClosedCallback(self) -> None:
                if self._on_closed is not None:
                    self._on_closed(self._connection)

        _DIRECTOR = _ClosedOnly
    return _DIRECTOR


class LatestValueWire:
    """A connected client wire; ``latest`` converts new values only (see the module docstring).

    Args:
        wire: The client's wire member (e.g. ``client.robot_state``).
        on_closed: Called with the connection when the peer closes it (or None).

    Attributes:
        connection: The Robot Raconteur ``WireConnection`` (``OutValue``, ``Close`` …).
        quiet: The per-value callback was replaced (False: this Robot Raconteur's wire has
            another layout, and the standard connection, converting every value, is used).
    """

    def __init__(self, wire: Any, on_closed: Any = None) -> None:
        require_robotraconteur()
        from RobotRaconteur import RobotRaconteurPython as RRP
        from RobotRaconteur import RobotRaconteurPythonUtil as RRU

        try:
            inner = wire._innerpipe.Connect()
            obj, kind = wire._obj, wire._innerpipe.Type
        except AttributeError:  # not the layout this was written for: the standard path
            self.connection = wire.Connect()
            self.connection.WireConnectionClosedCallback = on_closed
            self.quiet = False
            self._inner = None
            return
        self.connection = RRU.WireConnection(inner, kind, obj)
        director = _director_class()(self.connection, on_closed)
        inner.SetRRDirector(director, 0)
        director.__disown__()
        self.quiet = True
        self._inner, self._kind, self._obj = inner, kind, obj
        self._node = inner.GetNode()
        self._unpack = RRU.UnpackMessageElement
        self._array = RRP._UnpackFromRRArray
        self._nested = RRP.MessageElementNestedElementList
        self._index: dict[str, int] = {}

    def latest(self, since: Any = None) -> tuple[Any, Any]:
        """``(key, value)``: the newest value and its key (the sender's timestamp).

        ``value`` is None when there is no value yet, or when ``key == since`` (nothing new
        since the value read with that key: it is not converted again).

        Raises:
            RobotRaconteurException: the connection failed.
        """
        if self._inner is None:
            ok, value, ts = self.connection.TryGetInValue()
            return ((ts.seconds, ts.nanoseconds) if ok else None), (value if ok else None)
        key, raw = self._newest(since)
        if raw is None:
            return key, None
        return key, self._unpack(raw, self._kind, self._obj, self._node)

    def _newest(self, since: Any) -> tuple[Any, Any]:
        """``(key, raw message element)`` of the newest value, unconverted; the element is
        None when there is none yet or ``key == since``."""
        res = self._inner.TryGetInValue()
        if not res.res:
            return None, None
        key = (res.ts.seconds, res.ts.nanoseconds)
        return key, (None if key == since else res.value)

    def latest_fields(self, since: Any, names: tuple[str, ...]) -> tuple[Any, dict | None]:
        """``(key, {name: value})``: only the named members of the newest structure value.

        Each value is a numpy array: a number as shape (1,), a named array as its numbers in
        order (``ts`` of ``TimeSpec3[]``: the microseconds), None for a null or missing
        member. ``None`` instead of the dict as for :meth:`latest`. Over the standard
        connection (``quiet`` False) the values are the structure's attributes.

        Raises:
            RobotRaconteurException: the connection failed.
        """
        if self._inner is None:
            key, v = self.latest(since)
            return key, (None if v is None else {n: getattr(v, n, None) for n in names})
        key, raw = self._newest(since)
        if raw is None:
            return key, None
        elements = raw.GetData().Elements
        out: dict[str, Any] = {}
        for name in names:
            i = self._index.get(name)
            e = elements[i] if i is not None and i < len(elements) else None
            if e is None or e.ElementName != name:  # first read, or another layout
                self._index = {elements[j].ElementName: j for j in range(len(elements))}
                i = self._index.get(name)
                e = elements[i] if i is not None else None
            data = e.GetData() if e is not None else None
            if isinstance(data, self._nested):  # a named array: its one array of numbers
                data = data.Elements[0].GetData() if len(data.Elements) else None
            out[name] = self._array(data, None) if data is not None else None
        return key, out
