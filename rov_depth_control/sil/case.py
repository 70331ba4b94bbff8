"""
One experiment: an estimator case on a private domain (:class:`CaseRun`).

The recorder's part of it is here, not in the supervisor: it is started first,
stopped last (:data:`.graph.STOP_ORDER`, then the recorder), given
:data:`RECORDER_STOP_TIMEOUT` to finalize its bag, and waited for until it has
taken everything queued before its SIGINT.
"""

from __future__ import annotations

import os
import time
from typing import Any, Dict, Iterable, List, Mapping, Optional, Sequence

from .bags import recorded_topics
from .checks import stalled_nodes
from .config import node_arguments, SilConfig
from .dds import child_env, use_fastdds_profile
from .errors import SilError, UnavailableError
from .graph import GRAPH_NODES, LOOP_NODES, NODES, PUBLISHES, STOP_ORDER
from .probe import GraphProbe, TopicWatch, WATCHED
from .processes import Child, Supervisor
from .progress import Progress
from .. import graph, topics
from ..core import schedule
from ..core.controllers import CONTROLLERS

# The recorder finalizes the bag on SIGINT: it gets longer than the nodes.
RECORDER_STOP_TIMEOUT = 20.0


class CaseRun:
    """
    One estimator case on one private domain: start, connect, run, stop.

    Usable alone (tests drive it step by step: :meth:`start_graph`,
    :meth:`start_trajectory`, ...), or through :meth:`run`.
    """

    def __init__(self, cfg: SilConfig, case: str, domain_id: int,
                 progress: Optional[Progress] = None, marker: Optional[str] = None,
                 extra_params: Optional[Mapping[str, Mapping[str, Any]]] = None,
                 probe_keep: Optional[int] = None):
        self.cfg = cfg
        self.case = case
        self.domain_id = domain_id
        self.bag_dir = cfg.out / case
        self.log_dir = cfg.out / 'logs' / case
        self.progress = progress or Progress(open(os.devnull, 'w'))
        use_fastdds_profile(cfg.out / 'logs')
        self.env = child_env(domain_id, marker or str(cfg.out.absolute()))
        self.extra_params = extra_params or {}
        self.probe_keep = probe_keep  # samples the probe keeps per topic (None: all)
        self.sup = Supervisor(self.log_dir, self.env)
        self.probe: Optional[GraphProbe] = None
        self.times: Dict[str, float] = {}
        self.t0_ns: Optional[int] = None
        self.observed: Dict[str, TopicWatch] = {}  # what the probe received, per topic
        self.record: Dict[str, Any] = {}  # for sil_run.json, filled by run()
        self.recorder_drain_s: Optional[float] = None  # how long the recorder needed to catch up
        self._last_bag_scan, self._bag_lacks = 0.0, [topics.DEPTH]
        self._late_seen: Dict[str, int] = {}  # samples of each topic _lateness has read
        self._late_max: Optional[float] = None

    # -- pieces

    def overrides(self, name: str) -> Dict[str, Any]:
        """Return the parameters node ``name`` gets on top of the scenario's params file."""
        over: Dict[str, Any] = {}
        if name == 'recorder':
            over['bag_path'] = str(self.bag_dir)
            # Restarted (by a supervisor), it records into <case>.1 beside the first bag.
            over['if_exists'] = 'next'
        else:
            # The case's law (controller node) and estimator (estimator node).
            over['law'], over['estimator'] = CONTROLLERS[self.case]
        if self.cfg.lockstep:
            over['lockstep'] = True
            over['use_sim_time'] = True
            if name == 'recorder':  # lockstep publishers are transient local
                over['latched'] = True
        if name in LOOP_NODES and not self.cfg.lockstep:
            over['loop_report'] = str(self.log_dir / f'{name}.loop.json')
        # The first output waits for the subscribers already there (graph.py): the nodes
        # started before it (the recorder first, the trajectory's t = 0 last) and this
        # probe, on the topics it must hear from their first message.
        mode = graph.LOCKSTEP if self.cfg.lockstep else graph.REAL_TIME
        started = NODES[:NODES.index(name)]
        for param, wait in graph.NODES[name].waits.items():
            if mode in wait.modes:
                over[param] = graph.subscriber_wait(name, param, started, WATCHED)
                # The live node, started first, subscribes to every topic: one more.
                over[param] += bool(self.cfg.live)
        over.update(self.extra_params.get(name, {}))
        return over

    def argv(self, name: str) -> List[str]:
        return [str(self.cfg.executables[name]),
                *node_arguments(self.cfg.params_file, self.overrides(name))]

    def start_node(self, name: str) -> Child:
        if name == 'recorder':
            return self.sup.start(name, self.argv(name), stop_timeout=RECORDER_STOP_TIMEOUT,
                                  before_stop=self._drain_recorder)
        return self.sup.start(name, self.argv(name))

    def _drain_recorder(self, recorder: Child) -> None:
        """
        Wait until the recorder is idle, just before its SIGINT (its publishers are gone).

        Idle, i.e. it has taken every message its queues held (on a loaded machine it lags by
        seconds, and what is still queued at SIGINT would be lost).
        """
        self.recorder_drain_s = self.sup.wait_idle(recorder.name, RECORDER_STOP_TIMEOUT)

    def stop_order(self) -> List[str]:
        """
        Return the nodes in :data:`.graph.STOP_ORDER`, any others, the recorder last.

        The recorder goes last as it records until the end.
        """
        order = [n for n in STOP_ORDER if n in self.sup.children]
        order += [n for n in self.sup.children if n not in order and n != 'recorder']
        if 'recorder' in self.sup.children:
            order.append('recorder')
        return order

    def open(self) -> 'CaseRun':  # noqa: A003 (public API, the pair of close())
        self.probe = GraphProbe(self.domain_id, latched=self.cfg.lockstep, keep=self.probe_keep)
        self.sup.idle = self.probe.poll
        return self

    def close(self) -> None:
        """Stop every child (recorder last), then the probe. Safe to call twice."""
        try:
            self.sup.stop_all(self.stop_order())
        finally:
            self.sup.idle = None
            if self.probe is not None:
                self.probe.poll()
                self.observed = dict(self.probe.watches)
                self.probe.close()
                self.probe = None

    def __enter__(self) -> 'CaseRun':
        return self.open()

    def __exit__(self, *exc) -> None:
        self.close()

    # -- start-up

    def _recorder_report(self, wanted: Iterable[str]) -> str:
        _, subs = self.probe.endpoints('recorder')
        missing = [t for t in wanted if t not in subs]
        return ('recorder does not subscribe ' + ', '.join(missing)) if missing else ''

    def _graph_report(self, names: Iterable[str]) -> str:
        """Return what is missing from the graph, one line ('' when nothing)."""
        names = list(names)
        seen = self.probe.node_names()
        missing = [n for n in names if n not in seen]
        if missing:
            return 'not in the graph: ' + ', '.join(missing)
        gaps = []
        for node in names:
            have, _ = self.probe.endpoints(node)
            gaps += [f'{node} -> {t}' for t in PUBLISHES.get(node, ()) if t not in have]
        if gaps:
            return 'publishers not seen: ' + ', '.join(gaps)
        if 'recorder' in names:
            rec = self._recorder_report(t for n in names for t in PUBLISHES.get(n, ()))
            if rec:
                return rec
        if 'plant' in names and not self.probe.watches[topics.DEPTH].count:
            return f'no {topics.DEPTH} sample received'
        if 'recorder' in names and 'plant' in names and not self.cfg.lockstep:
            return self._bag_report(names)
        return ''

    def _bag_report(self, names: Sequence[str]) -> str:
        """
        Return what the recorder's bag lacks yet of what flows before t = 0 (real time).

        The recorder's side of each match: its bag holds the plant's samples (the
        held vehicle's) and, once the controller runs, its (zero) commands. A
        publisher's wait for subscribers sees only its own side, which discovery
        can tell seconds earlier; a bag that began later would lack the first
        seconds of that topic. /rov/thrust_applied flows only once the world
        runs (after t = 0): a bag lacking its first messages is warned of at the
        end. Not in lockstep: there the plant publishes sample 0 once and waits.
        """
        wanted = [topics.DEPTH] + (
            [topics.THRUST] if 'controller' in names else [])
        now = time.monotonic()
        if now - self._last_bag_scan > 0.2:  # a scan reads the bag: not at every poll
            self._last_bag_scan = now
            have = recorded_topics(self.bag_dir)
            self._bag_lacks = [t for t in wanted if not have.get(t)]
        if self._bag_lacks:
            return 'no ' + ', '.join(self._bag_lacks) + ' message in the bag yet'
        return ''

    def graph_ready(self, names: Sequence[str]) -> bool:
        return self._graph_report(names) == ''

    def wait_graph(self, names: Sequence[str] = GRAPH_NODES, timeout: Optional[float] = None
                   ) -> float:
        """
        Wait until the named nodes and what they need are seen.

        That is the nodes, their publishers, the recorder's subscriptions and depth samples; raise
        :class:`SilError` naming what is missing.
        """
        timeout = self.cfg.timeout if timeout is None else timeout
        return self.probe.wait_for(lambda: self.graph_ready(names), timeout,
                                   'graph connected', self.sup,
                                   lambda: self._graph_report(names))

    def start_graph(self) -> float:
        """
        Start the recorder, then plant, estimator, controller.

        Returns the seconds until connected.
        """
        t0 = time.monotonic()
        if self.cfg.live:
            self.start_live()
        self.start_node('recorder')
        # Its subscriptions exist before any publisher starts: the bag misses nothing.
        recorded = list(topics.RECORDED_TOPICS)
        self.probe.wait_for(lambda: not self._recorder_report(recorded), self.cfg.timeout,
                            'recorder subscribed', self.sup,
                            lambda: self._recorder_report(recorded))
        for name in GRAPH_NODES[1:]:
            self.start_node(name)
        self.wait_graph(GRAPH_NODES)
        if self.cfg.lockstep:
            self.check_lockstep()
        self.times['startup_s'] = time.monotonic() - t0
        return self.times['startup_s']

    def start_live(self) -> Child:
        """Start the live node (--live); it waits for nothing (run_sil says where it is)."""
        host, port = self.cfg.live
        params = {'host': host, 'port': port}
        if self.cfg.lockstep:
            params['use_sim_time'] = True
        argv = [str(self.cfg.executables['live']), '--ros-args']
        for name, value in params.items():
            argv += ['-p', f'{name}:={str(value).lower() if value is True else value}']
        return self.sup.start('live', argv)

    def check_lockstep(self) -> None:
        for name in GRAPH_NODES[1:]:
            if self.probe.get_parameter(name, 'lockstep') is None:
                raise UnavailableError(f"--lockstep is not available: node '{name}' has no "
                                       "'lockstep' parameter")

    def start_trajectory(self) -> None:
        """Start t = 0 of the experiment; return once its start and a reference are seen."""
        self.start_node('trajectory')
        self.times['trajectory_start'] = time.monotonic()
        ref = self.probe.watches[topics.REF_DEPTH]
        start = self.probe.watches[topics.REFERENCE_START]
        self.probe.wait_for(lambda: ref.count > 0 and start.count > 0, self.cfg.timeout,
                            f'{topics.REFERENCE_START} and a {topics.REF_DEPTH} sample',
                            self.sup)
        # The latched start, not the first reference the probe saw: a best-effort
        # subscription that matched after t = 0 misses the first samples.
        self.t0_ns = start.first_ns

    # -- the run

    def _reached(self, topic: str, t_ns: int) -> bool:
        w = self.probe.watches[topic]
        return w.last_ns is not None and w.last_ns >= t_ns

    def run_realtime(self) -> None:
        """Until the reference, the thrust and the depth reach the last control tick."""
        cfg = self.cfg
        last_tick = self.t0_ns + (cfg.n_ticks - 1) * cfg.t_c
        duration = cfg.scenario['duration']
        deadline = self.times['trajectory_start'] + duration + cfg.timeout
        traj = self.sup.children['trajectory']
        ref = self.probe.watches[topics.REF_DEPTH]
        while not all(self._reached(t, last_tick)
                      for t in (topics.REF_DEPTH, topics.THRUST, topics.DEPTH)):
            if traj.poll() == 0 and self._reached(topics.REF_DEPTH, last_tick):
                traj.expected_exit = True  # it ended by itself after the last tick
            self.sup.check()
            now = time.monotonic()
            if now > deadline:
                raise SilError(self._stall_message(f'{duration:g} s of reference not reached '
                                                   f'{cfg.timeout:g} s after the end'))
            if ref.last_wall is not None and now - ref.last_wall > cfg.timeout:
                raise SilError(f"node 'trajectory' stopped publishing {topics.REF_DEPTH} "
                               f'for {cfg.timeout:g} s: {traj.last_line() or "no output"}')
            self.probe.spin(0.05)
            if ref.last_ns is not None:
                self.progress.update(self.case, (ref.last_ns - self.t0_ns) / schedule.NS,
                                     duration, mode=self._mode(), late_s=self._lateness())

    def _mode(self) -> Optional[str]:
        """Return the controller's latest status the probe received (None: none yet)."""
        log = self.probe.statuses.get(topics.CONTROLLER_STATUS)
        return log[-1][1] if log else None

    def _lateness(self) -> Optional[float]:
        """
        Return the largest delay so far from a sample's stamp to its arrival here [s].

        Over the plant's /rov/depth and the controller's /rov/thrust from t = 0, by the
        middleware's reception time (not the probe's polling): a late tick, a stalled
        process or a slow hop all show in it (real time: stamps are the system clock's).
        Each call reads only the samples received since the last one.
        """
        for topic in (topics.DEPTH, topics.THRUST):
            w = self.probe.watches[topic]
            new = min(w.count - self._late_seen.get(topic, 0), len(w.stamps))
            self._late_seen[topic] = w.count
            for i in range(len(w.stamps) - new, len(w.stamps)):
                received = w.received[i]
                if received and self.t0_ns is not None and w.stamps[i] >= self.t0_ns:
                    late = (received - w.stamps[i]) / schedule.NS
                    self._late_max = max(self._late_max or 0.0, late)
        return self._late_max

    def _last_indices(self) -> Dict[str, Optional[int]]:
        """Per node, the index of its last output the probe saw (sample or tick)."""
        origin = self.t0_ns or 0
        out: Dict[str, Optional[int]] = {}
        for node, topic, period in (('plant', topics.DEPTH, self.cfg.t_p),
                                    ('controller', topics.THRUST, self.cfg.t_c),
                                    ('estimator', topics.DISTURBANCE_ESTIMATE, self.cfg.t_c),
                                    ('trajectory', topics.REF_DEPTH, self.cfg.t_c)):
            w = self.probe.watches[topic]
            out[node] = None if w.last_ns is None else int(round((w.last_ns - origin) / period))
        return out

    def _stall_message(self, what: str) -> str:
        last = self._last_indices()
        stalled = stalled_nodes(last, self.cfg.t_p, self.cfg.t_c) if self.cfg.lockstep else []
        pos = ', '.join(f'{n} {"-" if i is None else i}' for n, i in last.items())
        if stalled:
            name = stalled[0]
            line = self.sup.children[name].last_line() if name in self.sup.children else ''
            return (f"node '{name}' stopped progressing ({what}; last outputs: {pos})"
                    + (f': {line}' if line else ''))
        return f'{what} (last outputs: {pos})'

    def run_lockstep(self) -> None:
        """Until the plant has published its last sample; no progress for --timeout is an error."""
        cfg = self.cfg
        depth = self.probe.watches[topics.DEPTH]
        origin = self.t0_ns or 0
        last_sample = origin + (cfg.n_samples - 1) * cfg.t_p
        last_tick = origin + (cfg.n_ticks - 1) * cfg.t_c
        progress_at, seen = time.monotonic(), None
        while not (self._reached(topics.DEPTH, last_sample)
                   and self._reached(topics.THRUST, last_tick)):
            self.sup.check()
            stamps = tuple(w.last_ns for w in self.probe.watches.values())
            now = time.monotonic()
            if stamps != seen:
                seen, progress_at = stamps, now
            elif now - progress_at > cfg.timeout:
                raise SilError(self._stall_message(f'no progress for {cfg.timeout:g} s'))
            self.probe.spin(0.05)
            if depth.last_ns is not None:
                self.progress.update(self.case, (depth.last_ns - origin) / schedule.NS,
                                     cfg.scenario['duration'], 's simulated', mode=self._mode())

    def _run_measured(self) -> None:
        """
        Do the run proper, recording its time and each process's CPU share over it.

        The share is 1.0 for one core: where the time went.
        """
        cpu0 = {n: c.cpu_seconds() for n, c in self.sup.children.items()}
        wall0, own0 = time.monotonic(), time.process_time()
        (self.run_lockstep if self.cfg.lockstep else self.run_realtime)()
        self.times['run_s'] = time.monotonic() - self.times['trajectory_start']
        span = time.monotonic() - wall0
        load = {n: (c.cpu_seconds() - cpu0[n]) / span for n, c in self.sup.children.items()
                if cpu0.get(n) is not None and c.cpu_seconds() is not None}
        load['orchestrator'] = (time.process_time() - own0) / span
        self.record['cpu_share'] = {n: round(v, 3) for n, v in load.items()}

    def _record_lockstep_speed(self) -> None:
        """
        Record the speed of the loop alone (without process start-up).

        First to last thrust, as the probe took them (to within its 50 ms poll), against the time
        they span.
        """
        thrust = self.probe.watches[topics.THRUST]
        if thrust.count > 1:
            loop_s = thrust.walls[-1] - thrust.first_wall
            span_s = (thrust.stamps[-1] - thrust.first_ns) / schedule.NS
            self.record['loop_s'] = round(loop_s, 3)
            if loop_s > 0:
                self.record['loop_speed_vs_real_time'] = round(span_s / loop_s, 2)

    def _settle_recorder(self) -> None:
        """
        Wait until the recorder is idle, in lockstep, once every publisher is done but still there.

        A message the recorder's transport dropped is resent now (next heartbeat), not lost with
        its writer when the nodes stop. Idle = it has taken everything.
        """
        settle = self.sup.wait_idle('recorder', RECORDER_STOP_TIMEOUT)
        if settle is not None:
            self.record['recorder_settle_s'] = round(settle, 3)

    def _record_outcome(self, t_start: float) -> None:
        """Record times, exit codes and escalations into ``self.record`` (on every path out)."""
        self.record['wall_time_s'] = round(time.monotonic() - t_start, 3)
        self.record.update({k: round(v, 3) for k, v in self.times.items()
                            if k != 'trajectory_start'})
        self.record['exit_codes'] = self.sup.exit_codes()
        if self.recorder_drain_s is not None:
            self.record['recorder_drain_s'] = round(self.recorder_drain_s, 3)
        esc = self.sup.escalations()
        if esc:
            self.record['escalations'] = esc

    def run(self) -> Dict[str, Any]:
        """
        Run the whole case; return its record for sil_run.json.

        Also on failure: raises :class:`SilError` after filling ``self.record``.
        """
        t_start = time.monotonic()
        self.record = {'domain_id': self.domain_id, 'bag': str(self.bag_dir),
                       'logs': str(self.log_dir), 'status': 'running'}
        try:
            with self:
                self.start_graph()
                self.start_trajectory()
                self._run_measured()
                if self.cfg.lockstep:
                    self._record_lockstep_speed()
                    self._settle_recorder()
                self.progress.clear()
            self.record['status'] = 'ok'
        except BaseException as exc:
            self.record['status'] = 'interrupted' if isinstance(exc, KeyboardInterrupt) \
                else 'failed'
            self.record['error'] = str(exc) or type(exc).__name__
            raise
        finally:
            self.progress.clear()
            self._record_outcome(t_start)
        return self.record
