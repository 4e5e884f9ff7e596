"""A sink that records a predictive controller's decisions, one fixed-size row per sample."""

from __future__ import annotations

from collections.abc import Callable, Mapping

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import LeafSystem

from .base import _NO_DECISION, Decision

MESSAGES_KEPT = 20
"""How many fallback messages a `DecisionLogger` keeps (the first ones, with their times)."""


class _Column:
    """A growing array of rows of one shape and dtype (capacity doubled as needed)."""

    def __init__(self, row, dtype):
        row = np.asarray(row, dtype=dtype)
        self._data = np.empty((16,) + row.shape, dtype=row.dtype)
        self.size = 0

    def append(self, row) -> None:
        row = np.asarray(row, dtype=self._data.dtype)
        if row.shape != self._data.shape[1:]:
            raise ValueError(f"a row of shape {row.shape} in a column of rows "
                             f"{self._data.shape[1:]}")
        if self.size == self._data.shape[0]:
            grown = np.empty((2 * self.size,) + self._data.shape[1:], self._data.dtype)
            grown[: self.size] = self._data
            self._data = grown
        self._data[self.size] = row
        self.size += 1

    def values(self) -> np.ndarray:
        return self._data[: self.size].copy()

    @property
    def nbytes(self) -> int:
        """Bytes held (the capacity, at most twice the rows recorded)."""
        return self._data.nbytes


class DecisionLogger(LeafSystem):
    """Records the `Decision` on its input at every sample (like Drake's VectorLogSink).

    @system
    name: DecisionLogger
    input_ports:
    - decision
    @endsystem

    Connect ``predicted_trajectory`` of a `SampledDataController`. Each sample adds one
    row of fixed size to every column (`columns`, `column`): the time ``t``, the inputs
    ``u`` and ``v``, the (augmented) state ``x0`` at the sample and ``x_end`` at the
    horizon's end of the prediction, ``solve_time`` and ``preparation_time`` [s],
    ``iterations``, ``kkt``, ``objective`` (NaN for a fallback), ``soft_violation``
    (`SolverStatus`), ``success``, ``converged``, ``fallback`` and ``time_limited``; with
    ``predictions`` also the whole predictions ``x_pred`` (N+1, n) and ``u_pred`` (N, m);
    and one column per entry of ``reducers`` ({name: decision -> array of a fixed
    shape}). Only the latest decision is kept whole (``last``, with its OCP solution),
    with the first decision's ``memory`` (``first_memory``) and the first
    `MESSAGES_KEPT` fallback messages (``fallback_messages``, (t, message) pairs): the
    memory a run holds grows by the rows alone (``nbytes``).

    Drake publishes at t_k before handling that instant's updates, so the decision of
    t_k is recorded at the initialisation (k = 0) or at t_{k+1}: a run ending at t_end
    holds the decisions of the samples before t_end.
    """

    def __init__(self, period: float, predictions: bool = False,
                 reducers: Mapping[str, Callable[[Decision], object]] | None = None):
        super().__init__()
        self._input = self.DeclareAbstractInputPort("decision", AbstractValue.Make(_NO_DECISION))
        self.DeclareInitializationPublishEvent(self._record)
        self.DeclarePeriodicPublishEvent(period, period, self._record)
        self.predictions = bool(predictions)
        self.reducers = dict(reducers or {})
        for name in self.reducers:
            if name in _ROW_FIELDS or name in ("x_pred", "u_pred"):
                raise ValueError(f"reducer {name!r} would replace a recorded column")
        self.clear()

    def get_decision_input_port(self):
        return self._input

    def clear(self):
        """Forget what was recorded."""
        self._columns: dict[str, _Column] = {}
        self.last: Decision | None = None
        self.first_memory: dict = {}
        self.fallback_messages: list[tuple[float, str]] = []

    def __len__(self) -> int:
        return self._columns["t"].size if self._columns else 0

    def record(self, d: Decision) -> None:
        """Add the row of ``d`` (a decision later than the last one recorded)."""
        if self.last is not None and not d.t > self.last.t:
            return
        row = _row(d)
        if self.predictions:
            row["x_pred"], row["u_pred"] = d.x_pred, d.u_pred
        for name, reduce in self.reducers.items():
            row[name] = reduce(d)
        if not self._columns:
            self._columns = {name: _Column(value, _dtype(name, value))
                             for name, value in row.items()}
            self.first_memory = dict(d.memory)
        for name, value in row.items():
            self._columns[name].append(value)
        if d.status.fallback and len(self.fallback_messages) < MESSAGES_KEPT:
            self.fallback_messages.append((float(d.t), d.status.message))
        self.last = d

    def column(self, name: str) -> np.ndarray:
        """The recorded rows of one column (sample along axis 0)."""
        if not self._columns:
            return np.zeros(0)
        try:
            return self._columns[name].values()
        except KeyError:
            raise KeyError(f"no column {name!r}; recorded: {', '.join(self._columns)}") from None

    def columns(self) -> dict[str, np.ndarray]:
        """Every column, {name: rows}."""
        return {name: c.values() for name, c in self._columns.items()}

    @property
    def nbytes(self) -> int:
        """Bytes held by the columns (their capacity: at most twice the rows recorded)."""
        return sum(c.nbytes for c in self._columns.values())

    def _record(self, context):
        d = self._input.Eval(context)
        if isinstance(d, Decision):
            self.record(d)


_ROW_FIELDS = ("t", "u", "v", "x0", "x_end", "solve_time", "preparation_time", "iterations",
               "kkt", "objective", "soft_violation", "success", "converged", "fallback",
               "time_limited")


def _row(d: Decision) -> dict:
    s = d.status
    return {"t": d.t, "u": d.u, "v": d.v, "x0": d.x_pred[0], "x_end": d.x_pred[-1],
            "solve_time": s.solve_time, "preparation_time": s.preparation_time,
            "iterations": s.iterations, "kkt": s.kkt_residual,
            "objective": d.solution.objective if d.solution is not None else np.nan,
            "soft_violation": s.soft_violation,
            "success": s.success, "converged": s.converged, "fallback": s.fallback,
            "time_limited": s.time_limited}


def _dtype(name: str, value):
    if name in ("success", "converged", "fallback", "time_limited"):
        return bool
    if name == "iterations":
        return np.int64
    return float
