"""
Estimator node: the online disturbance estimate d_hat of Algs. 1-3 on topics.

==========  ===================================================================
subscribes  /rov/depth, /rov/velocity, /rov/acceleration (the plant sample),
            /rov/reference/{depth,velocity,acceleration}, the thrust over each
            plant step (``estimator_thrust``: /rov/thrust_applied, after the
            thrusters; or /rov/thrust, commanded); /rov/thrust in real time
            (the tick)
computes    once per control tick, on the sample core/schedule.py prescribes:
            train on (state, sigma, f = u - m z_ddot) (core.training), then
            d_hat (core.estimators)
publishes   /rov/disturbance_estimate stamped t_k, for tick k+1
parameters  the estimator's hyperparameters, SCENARIO (core/params.py), the
            node's own below; service ``~/reset`` (std_srvs/Trigger)
==========  ===================================================================

u in f is the thrust over the step that produced sample j (core/training.py):
``applied``, /rov/thrust_applied stamped exactly t_j - Tp (only a vehicle that
measures its thrust has it); or ``commanded``, the /rov/thrust in effect over
that step (lockstep: of tick ``command_tick_for_sample``). Without that
message the sample is not learned from (no guess at u); lockstep waits for
it. Real time: the
tick is each thrust command u_k (stamp t_k), on the newest inputs at or before
t_k, none older than ``state_timeout``; lockstep: tick k as soon as its sample,
reference and applied thrust are in (tick k needs no u_k: they are all out
before it, so d_hat_k is computed while the controller works).

The kind (``estimator`` = none | perceptron | rbf_gd | rbf_pinv | exact_model |
disturbance_observer | indi | indi_naive, or an installed plugin's name,
core/plugins.py) comes from core.estimators.make_estimator;
changing it (or any hyperparameter) at run time, or calling ``~/reset``,
restarts from the initial weights. An estimator that raises in a step gives
NaN for that tick (the controller's fallback) and restarts. No other
node depends on the kind.
"""

from __future__ import annotations

from functools import partial
import math
from typing import Union

from rclpy.node import Node
from std_srvs.srv import Trigger

from .input_buffers import StampedRecords
from .. import graph, topics
from ..core import estimators, plugins, schedule, training
from ..core.schedule import NS
from ..core.trajectory import Reference
from ..ros.driver import Driver, Lacking, Ready
from ..ros.lifecycle import run
from ..ros.lockstep import Lockstep
from ..ros.node_parameters import NodeParameters
from ..ros.real_time import RealTime

_OTHERS = ('estimator_thrust', 'mass', 'lambda', 'plant_rate', 'control_rate', 'duration')


def scenario_parameters():
    """
    Return (the names whose change restarts the estimator, every scenario name declared).

    Every estimator's, the installed plugins' included (core/plugins.py), so
    the kind may change at run time and a params file may set any of them.
    """
    restart = ('estimator',) + estimators.all_parameters()
    return restart, tuple(dict.fromkeys(restart + _OTHERS))


EXTRA = graph.NODES['estimator'].parameters  # the node's own, with their ranges


def _store(records, field, t_ns: int, value: float, _received_ns: int) -> None:
    records.put(t_ns, field, value)


class EstimatorNode(Node):
    """d_hat for the FL law, from a core estimator chosen by the ``estimator`` parameter."""

    driver: Driver  # when the tick runs (real time, lockstep); lifecycle.run spins it
    failed = False  # lifecycle.run's exit code: the node's end is never a failure

    def __init__(self, **kwargs):
        super().__init__('estimator', **kwargs)
        self.restart_params, scenario = scenario_parameters()
        self.params = NodeParameters(self, scenario, EXTRA, self._on_params)
        v = self.params.values
        self.t_p = schedule.period_ns(v['plant_rate'])
        self.t_c = schedule.period_ns(v['control_rate'])
        self.lockstep = v['lockstep']
        self.est = estimators.make_estimator(v['estimator'], v)  # PluginError: exit 2
        self.failures = 0            # steps the estimator raised in
        self.d_hat = 0.0             # last finite estimate (the initial weights give 0)
        self.last_sample_ns = None   # the sample last learned from
        self.rejected_targets = 0    # targets refused by the sanity bound
        self.unpaired = 0            # samples not learned from: their applied thrust unknown

        self.skipped = 0             # real-time ticks without a fresh sample or reference
        self.nonfinite_thrusts = 0

        self.samples = StampedRecords(('z', 'z_dot', 'z_ddot'), topics=topics.SAMPLE_TOPICS)
        self.refs = StampedRecords(('z', 'z_dot', 'z_ddot'), topics=topics.REFERENCE_TOPICS)
        # The u of each target: applied (by step start) or commanded (by tick).
        self.uses_applied = training.uses_applied_thrust(v)
        self.thrusts = StampedRecords(('u',), topics=(
            topics.THRUST_APPLIED if self.uses_applied else topics.THRUST,))
        if self.lockstep:
            self.driver = Lockstep(self, schedule.n_ticks(v['duration'], self.t_c),
                                   self._lockstep_ready, self._lockstep_step,
                                   v['stall_warning'], what='estimator tick')
        else:
            # The tick is each /rov/thrust message; d_hat of tick k is due before tick
            # k+1: one control period after t_k.
            self.driver = RealTime(self)
            self.driver.create_trigger(topics.THRUST, self._tick, deadline_period_ns=self.t_c)
        for records in (self.samples, self.refs, self.thrusts):
            for field, topic in records.topics.items():
                if self.lockstep or topic != topics.THRUST:  # real time: the trigger's
                    self.driver.create_subscription(topic, partial(_store, records, field))
        self._pub = self.driver.create_publisher(topics.DISTURBANCE_ESTIMATE)
        self.create_service(Trigger, '~/reset', self._on_reset)
        self.get_logger().info(f"estimator: {v['estimator']}")

    def _tick(self, t_k: int, u_k: float) -> None:
        """Real time: the tick of u_k, on the newest sample and reference at or before t_k."""
        if not math.isfinite(u_k):
            # The plant holds its last valid command, so the thrust history skips it too.
            self.nonfinite_thrusts += 1
            self.get_logger().warning(f'non-finite thrust ignored ({self.nonfinite_thrusts} '
                                      'since start)', throttle_duration_sec=1.0)
            return
        if not self.uses_applied:
            self.thrusts.put(t_k, 'u', u_k)
        sample = self.samples.latest(at_or_before=t_k)
        ref = self.refs.latest(at_or_before=t_k)
        if sample is None or ref is None or \
                (t_k - sample[0]) / NS > self.params['state_timeout']:
            self.skipped += 1
            self.get_logger().warning(
                'no fresh plant sample or reference at the control tick: no estimate '
                f'({self.skipped} ticks so far)', throttle_duration_sec=1.0)
            return
        if sample[0] == self.last_sample_ns:
            d_hat = self.d_hat  # the plant has not moved since: nothing new to learn
        else:
            d_hat = self.estimate(*sample, ref[1])
        self._publish(t_k, d_hat)
        self.driver.tick(t_k)

    def _lockstep_ready(self, k: int) -> Union[Ready, Lacking]:
        """Tick k's sample, reference (the controller's) and applied thrust, or what lacks."""
        t_k = k * self.t_c
        t_j = schedule.sample_for_tick(k, self.t_p, self.t_c) * self.t_p
        sample, ref = self.samples.get(t_j), self.refs.get(t_k)
        behind = training.has_step_behind(t_j, self.t_p)  # sample 0 has no thrust behind it
        if sample is None or ref is None or (behind and self._thrust_for(t_j) is None):
            # In the order they usually come: refs (ahead), the thrust (published
            # with the step or before it), then the sample's depth, velocity, accel.
            return Lacking(tuple(
                self.refs.lacking(t_k)
                + (self.thrusts.lacking(self._thrust_stamp(t_j)) if behind else [])
                + self.samples.lacking(t_j)))
        return Ready((t_k, t_j, sample, ref))

    def _lockstep_step(self, _k: int, inputs) -> None:
        t_k, t_j, sample, ref = inputs
        self._publish(t_k, self.estimate(t_j, sample, ref))
        self.samples.prune(t_j)
        self.refs.prune(t_k)
        if training.has_step_behind(t_j, self.t_p):
            self.thrusts.prune(self._thrust_stamp(t_j))

    def estimate(self, t_j: int, sample, ref) -> float:
        """Train on plant sample ``t_j`` (Algs. 1-3), return d_hat (NaN if rejected)."""
        if not training.has_step_behind(t_j, self.t_p):
            return self.d_hat  # sample 0: no step behind it, nothing to learn
        applied = self._thrust_for(t_j)
        if applied is None:
            # The thrust that produced this acceleration is unknown (lost or late).
            self.unpaired += 1
            self.get_logger().warning(
                f'no {self.thrusts.topics["u"]} for the step before sample {t_j} ns: not '
                f'learned from ({self.unpaired} so far)', throttle_duration_sec=1.0)
            return self.d_hat
        p = self.params
        inp = training.sample(*sample, Reference(*ref), applied[0], p['mass'], p['lambda'])
        screened, rejected = training.screen(inp, p['target_limit'])
        if rejected:
            self.rejected_targets += 1
            self.get_logger().warning(
                f'training target {inp.target:.3g} N beyond target_limit '
                f'{p["target_limit"]:g} N not learned from ({self.rejected_targets} so far)',
                throttle_duration_sec=1.0)
        d_hat = self._step(screened)
        self.last_sample_ns = t_j
        if math.isfinite(d_hat):
            self.d_hat = d_hat
        return d_hat

    def _step(self, inp) -> float:
        """
        Return the estimator's d_hat of ``inp``; NaN where it raised or it has none.

        NaN is what the controller's fallback takes (conventional FL, ``fallback:
        estimate non-finite``), as for a sample the estimator rejects; a raise
        also builds it afresh: it may have left its state half-updated.
        """
        if self.est is None:  # a change of its parameters that could not build it
            return math.nan
        try:
            return float(self.est.step(inp))
        except Exception as exc:  # a plugin's (or a bug's): the node keeps estimating
            self.failures += 1
            self.get_logger().error(
                f'estimator {self.params["estimator"]} raised {plugins.one_line(exc)}: '
                f'd_hat NaN (the controller falls back), built afresh '
                f'({self.failures} so far)', throttle_duration_sec=1.0)
            self._restart('it raised')
            return math.nan

    def _thrust_stamp(self, t_j: int) -> int:
        """Return the stamp of the thrust over the step ending at sample ``t_j`` (lockstep)."""
        if self.uses_applied:
            return t_j - self.t_p  # /rov/thrust_applied: stamped with its step's start
        return training.command_tick_for_sample(t_j, self.t_p, self.t_c) * self.t_c

    def _thrust_for(self, t_j: int):
        """Return (u,) over the step ending at sample ``t_j``, or None if not received."""
        if self.uses_applied or self.lockstep:
            return self.thrusts.get(self._thrust_stamp(t_j))
        # Real time: the command in effect, as the plant holds it (latest at the step's start).
        latest = self.thrusts.latest(at_or_before=t_j - self.t_p)
        return None if latest is None else latest[1]

    def _publish(self, t_k: int, d_hat: float) -> None:
        self._pub.publish(t_k, d_hat)

    def _restart(self, why: str) -> None:
        self.d_hat = 0.0
        self.last_sample_ns = None
        kind = self.params['estimator']
        try:
            self.est = estimators.make_estimator(kind, self.params.values)
        except ValueError as exc:  # a plugin's constructor refused the new values
            self.est = None
            self.get_logger().error(f'{exc}: no estimate until its parameters change ({why})')
            return
        self.get_logger().info(f'estimator {kind}: initial weights ({why})')

    def _on_reset(self, request, response):
        kind = self.params['estimator']
        if self.est is None:
            response.success = False
            response.message = f'{kind}: not built (see the log)'
            return response
        self.est.reset()
        self.d_hat = 0.0
        self.last_sample_ns = None
        response.success = True
        response.message = f'{kind}: weights reset to their initial values'
        self.get_logger().info(response.message)
        return response

    def _on_params(self, changed) -> None:
        if any(name in self.restart_params for name in changed):
            self._restart('parameters changed: ' + ', '.join(sorted(changed)))


def main(args=None):
    return run(EstimatorNode, args, 'estimator')


if __name__ == '__main__':
    raise SystemExit(main())
