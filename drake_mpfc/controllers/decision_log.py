"""A sink that records a predictive controller's decisions, one per sample."""

from __future__ import annotations

from pydrake.common.value import AbstractValue
from pydrake.systems.framework import LeafSystem

from .base import _NO_DECISION, Decision


class DecisionLogger(LeafSystem):
    """Records the `Decision` on its input at every sample (like Drake's VectorLogSink).

    @system
    name: DecisionLogger
    input_ports:
    - decision
    @endsystem

    Connect ``predicted_trajectory`` of a `SampledDataController`; ``decisions`` lists
    what was recorded, in time order, one entry per sample (``Decision.t`` says when it
    was made). Drake publishes at t_k before handling that instant's updates, so the
    decision of t_k is recorded at the initialisation (k = 0) or at t_{k+1}: a run
    ending at t_end holds the decisions of the samples before t_end.
    """

    def __init__(self, period: float):
        super().__init__()
        self._input = self.DeclareAbstractInputPort("decision", AbstractValue.Make(_NO_DECISION))
        self.DeclareInitializationPublishEvent(self._record)
        self.DeclarePeriodicPublishEvent(period, period, self._record)
        self.decisions: list[Decision] = []

    def get_decision_input_port(self):
        return self._input

    def clear(self):
        self.decisions.clear()

    def _record(self, context):
        d = self._input.Eval(context)
        if isinstance(d, Decision) and (not self.decisions or d.t > self.decisions[-1].t):
            self.decisions.append(d)
