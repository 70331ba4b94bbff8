"""The run of ``rov-depth bench``: validation, the baselines, the node graph, bench.json/.md."""

from __future__ import annotations

from dataclasses import dataclass, replace
import json
import os
from pathlib import Path
import sys
import time
from typing import Any, Dict, List, Mapping, Optional, Sequence

from .meters import CpuMeter, loadavg, machine_info
from .report import markdown, verdict
from .stats import (after_warmup, LATE_FACTOR, latency_stats, logged_cpu_percent, loop_latency,
                    period_stats, topic_rates, WARMUP_S)
from ..timing_log import ECHO_IN, read_log, rows, TICK, TIMER

PACKAGE = 'rov_depth_control'
DEFAULT_DURATION = 20.0
DEFAULT_ESTIMATOR = 'rbf_pinv'  # Alg. 3, the heaviest estimator
FIFO_PRIORITY = 10
# The graph runs once per executor of the plant and the controller (their ``executor``
# parameter): today's own loops, then rclpy's EventsExecutor with typed callbacks.
EXECUTORS = ('own_loop', 'events', 'single')
DEFAULT_EXECUTORS = ('own_loop', 'events')


class BenchError(RuntimeError):
    """The benchmark could not produce its figures; one line saying why."""


@dataclass
class BenchConfig:
    """A validated benchmark run (see :func:`prepare`)."""

    out: Path
    estimator: str
    sil: Any  # sil.SilConfig of the graph run (scenario, executables, bag location)
    timeout: float = 30.0
    fifo: Sequence[str] = ()  # nodes raised to SCHED_FIFO (an experiment; default none)
    executors: Sequence[str] = DEFAULT_EXECUTORS  # the plant's and controller's, one run each
    # One more run of the first executor's, watched by a live client: 'after' it, or
    # 'before' it (the machine's load drifts: both orders tell it from the client's cost).
    live: str = ''

    @property
    def scenario(self) -> Dict[str, Any]:
        return self.sil.scenario

    @property
    def duration(self) -> float:
        return float(self.scenario['duration'])

    @property
    def t_p(self) -> int:
        return self.sil.t_p

    @property
    def t_c(self) -> int:
        return self.sil.t_c


def prepare(out: Path, duration: float = DEFAULT_DURATION, estimator: str = DEFAULT_ESTIMATOR,
            params_file: Optional[Path] = None, timeout: float = 30.0,
            fifo: Sequence[str] = (), executors: Sequence[str] = DEFAULT_EXECUTORS,
            live: str = '') -> BenchConfig:
    """
    Validate everything before anything starts.

    Raises ParameterError or :class:`~rov_depth_control.sil.SilError` with one line.
    """
    from .. import sil
    from ..core import params as core_params
    from ..sil.graph import NODES
    core_params.validate('estimator', estimator)
    for name in fifo:
        if name not in NODES:
            raise sil.SilError(f"--sched-fifo: unknown node '{name}' (nodes: "
                               f"{', '.join(NODES)})")
    if not executors or len(set(executors)) != len(executors) or \
            not set(executors) <= set(EXECUTORS):
        raise sil.SilError(f"--executors: {','.join(executors) or 'none'}: distinct names of "
                           f"{', '.join(EXECUTORS)}")
    if fifo:
        try:  # refused without root / CAP_SYS_NICE: say so before anything starts
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(1))
            os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
        except (OSError, AttributeError) as exc:
            raise sil.SilError(f'--sched-fifo needs root or CAP_SYS_NICE: '
                               f'{getattr(exc, "strerror", None) or exc}') from None
    scfg = sil.prepare(Path(out) / 'graph', [estimator], params_file, {'duration': duration},
                       timeout=timeout)
    if live not in ('', 'after', 'before'):
        raise sil.SilError(f"--live: {live!r}: 'after' or 'before'")
    if live:
        from ..sil.executables import find_executable
        scfg.executables['live'] = find_executable('live')
    for name in ('bench.json', 'bench.md'):
        if (Path(out) / name).exists():
            raise sil.SilError(f"'{Path(out) / name}' exists already: choose a new --out")
    return BenchConfig(out=Path(out), estimator=estimator, sil=scfg, timeout=timeout,
                       fifo=tuple(fifo), executors=tuple(executors), live=live)


# ------------------------------------------------------------------ baselines


def _baseline_argv(what: str, *args: str) -> List[str]:
    return [sys.executable, '-m', f'{PACKAGE}.bench', what, *args]


def _run_baseline(cfg: BenchConfig, name: str, procs: Mapping[str, List[str]], main: str,
                  progress) -> Dict[str, int]:
    """
    Start ``procs``, wait for ``main`` to end by itself, stop the others.

    The last one of ``procs`` is ``main``. Each on its own private domain, as the graph.
    """
    import domain_coordinator

    from ..sil.dds import child_env, use_fastdds_profile
    from ..sil.errors import SilError
    from ..sil.processes import Supervisor
    with domain_coordinator.domain_id() as dom:
        use_fastdds_profile(cfg.out / 'logs')
        env = child_env(dom, str(cfg.out.absolute()) + ':bench')
        progress.line(f'bench: baseline {name} ({cfg.duration:g} s) on ROS_DOMAIN_ID {dom}')
        with Supervisor(cfg.out / 'logs' / 'baseline', env) as sup:
            for proc, argv in procs.items():
                sup.start(proc, argv)
            child = sup.children[main]
            child.expected_exit = True  # it ends by itself; its exit code is checked below
            limit = time.monotonic() + cfg.duration + WARMUP_S + cfg.timeout
            while child.poll() is None:
                sup.check()
                if time.monotonic() > limit:
                    raise SilError(f"baseline '{main}' did not end within "
                                   f'{cfg.duration + cfg.timeout:g} s: '
                                   f'{child.last_line() or "no output"}')
                time.sleep(0.05)
            if child.poll() != 0:
                raise SilError(child.failure())
            codes = {}
            for proc in procs:
                codes[proc] = sup.stop(proc)
    return codes


def run_baselines(cfg: BenchConfig, progress) -> Dict[str, Any]:
    """Run the bare timers at the plant's and the controller's rates, then the bare round trip."""
    d = cfg.out / 'timing'
    d.mkdir(parents=True, exist_ok=True)
    dur = f'{cfg.duration:g}'
    out: Dict[str, Any] = {'timer': {}, 'cpu_percent': {}}
    for role, rate, period in (('plant', cfg.scenario['plant_rate'], cfg.t_p),
                               ('controller', cfg.scenario['control_rate'], cfg.t_c)):
        path = d / f'baseline_timer_{role}.bin'
        _run_baseline(cfg, f'timer at {rate:g} Hz', {f'timer_{role}': _baseline_argv(
            'timer', '--rate', repr(float(rate)), '--duration', dur, '--out', str(path))},
            f'timer_{role}', progress)
        out['timer'][role] = period_stats(after_warmup(rows(read_log(path), TIMER)[:, 0]),
                                          period)
        out['cpu_percent'][f'timer_{rate:g}Hz'] = logged_cpu_percent(path)
    src, echo = d / 'baseline_rt_source.bin', d / 'baseline_rt_echo.bin'
    rate = cfg.scenario['control_rate']
    _run_baseline(cfg, f'round trip at {rate:g} Hz', {
        'rt_echo': _baseline_argv('rt-echo', '--out', str(echo)),
        'rt_source': _baseline_argv('rt-source', '--rate', repr(float(rate)), '--duration', dur,
                                    '--out', str(src))}, 'rt_source', progress)
    log = read_log(src)
    ticks = after_warmup(rows(log, TIMER)[:, 0])
    back = rows(log, ECHO_IN)
    back = back[back[:, 0] >= (ticks[0] if ticks.size else 0)]
    out['round_trip'] = latency_stats(back[:, 1] - back[:, 0])
    out['round_trip']['sent'] = int(ticks.size)
    out['round_trip']['rate_hz'] = float(rate)
    out['cpu_percent']['rt_source'] = logged_cpu_percent(src)
    out['cpu_percent']['rt_echo'] = logged_cpu_percent(echo)
    return out


# ------------------------------------------------------------------ the node graph


def set_fifo(pid: int, priority: int = FIFO_PRIORITY) -> int:
    """
    Set SCHED_FIFO for every thread of a process (the executor's and the middleware's).

    Returns how many threads. The kernel's RT throttling (95 % of each second) stays.
    """
    n = 0
    for task in Path(f'/proc/{pid}/task').iterdir():
        try:
            os.sched_setscheduler(int(task.name), os.SCHED_FIFO, os.sched_param(priority))
            n += 1
        except ProcessLookupError:
            continue
    return n


def graph_dir(executor: str, live: bool = False) -> str:
    """Return the directory name of the graph run whose plant and controller use ``executor``."""
    name = 'graph' if executor == EXECUTORS[0] else f'graph-{executor}'
    return name + '-live' if live else name


LIVE_CLIENT = 'live_client'
# What the client prints once it has subscribed to every channel (live/client.py).
_SUBSCRIBED = 'subscribed to '


def _free_port(host: str) -> int:
    import socket
    with socket.socket() as s:
        s.bind((host, 0))
        return s.getsockname()[1]


def _start_live_client(cr, timeout: float) -> None:
    """Start a Foxglove WebSocket client of the live node; return once it has subscribed."""
    from ..sil.errors import SilError
    host, port = cr.cfg.live
    child = cr.sup.start(LIVE_CLIENT, [sys.executable, '-m', f'{PACKAGE}.live.client',
                                       f'ws://{host}:{port}', '--timeout', f'{timeout:g}'])
    limit = time.monotonic() + timeout
    while _SUBSCRIBED not in child.log_path.read_text():
        cr.sup.check()
        if time.monotonic() > limit:
            raise SilError(f'the live client did not subscribe within {timeout:g} s: '
                           f'{child.last_line() or "no output"}')
        cr.probe.spin(0.05)


def _live_received(log_path: Path) -> Dict[str, int]:
    """Return what the client received per topic: the JSON line it prints when it ends."""
    for line in reversed(log_path.read_text().splitlines()):
        if line.startswith('{'):
            return json.loads(line).get('received', {})
    return {}


def run_graph(cfg: BenchConfig, progress, executor: str = EXECUTORS[0],
              live: bool = False) -> Dict[str, Any]:
    """
    Run the node graph as ``rov-depth sil`` runs it, with timing logs on.

    The plant's and the controller's timing logs are on, and their ``executor`` parameter is
    ``executor``; the figures are over the experiment's window. ``live``: with the live
    node (``rov-depth sil --live``) and a WebSocket client subscribed to every topic.
    """
    import domain_coordinator

    from ..sil.case import CaseRun
    from ..sil.config import write_params_file
    name = graph_dir(executor, live)
    scfg = replace(cfg.sil, out=cfg.out / name, params_file=cfg.out / name / 'logs'
                   / 'scenario.yaml',
                   live=('127.0.0.1', _free_port('127.0.0.1')) if live else None)
    case = cfg.estimator
    d = cfg.out / 'timing' / (name[len('graph-'):] if name != 'graph' else '')
    d.mkdir(parents=True, exist_ok=True)
    logs = {'plant': d / 'plant.bin', 'controller': d / 'controller.bin'}
    write_params_file(scfg.params_file, scfg.scenario, scfg.node_values)
    extra = {node: {'timing_log': str(path), 'executor': executor}
             for node, path in logs.items()}
    with domain_coordinator.domain_id() as dom:
        progress.line(f'bench: node graph ({case}, {cfg.duration:g} s, with the recorder; '
                      f'plant and controller on {executor}'
                      + ('; the live node and a client subscribed to every topic' if live
                         else '') + f') on ROS_DOMAIN_ID {dom}')
        cr = CaseRun(scfg, case, dom, progress, extra_params=extra)
        with cr:
            cr.start_graph()
            if live:
                _start_live_client(cr, cfg.timeout)
            fifo = {n: set_fifo(cr.sup.children[n].pid) for n in cfg.fifo}
            cr.start_trajectory()
            meter = CpuMeter({n: c.pid for n, c in cr.sup.children.items()})
            meter.start()
            cr.run_realtime()
            cpu = meter.stop()
        progress.clear()
    missing = [n for n, p in logs.items() if not p.exists()]
    if missing:
        raise BenchError(f"node '{missing[0]}' wrote no timing log: the installed nodes do not "
                         "have the 'timing_log' parameter (reinstall the package?)")
    start = cr.t0_ns
    end = start + scfg.n_ticks * scfg.t_c
    plant, controller = read_log(logs['plant']), read_log(logs['controller'])
    p_timer = rows(plant, TIMER)
    p_timer = p_timer[(p_timer[:, 0] >= start) & (p_timer[:, 0] < end)]
    c_ticks = rows(controller, TICK)[:, 0]
    c_ticks = c_ticks[(c_ticks >= start) & (c_ticks < end)]
    out: Dict[str, Any] = {
        'timer': {'plant': period_stats(p_timer[:, 0], scfg.t_p),
                  'controller': period_stats(c_ticks, scfg.t_c)},
        'window_start_ns': int(start), 'window_s': (end - start) / 1e9,
        'domain_id': dom,
        'sched_fifo_threads': fifo,
    }
    # The plant publishes every sample that fell due: callbacks with none, with several.
    out['timer']['plant']['callbacks_without_sample'] = int((p_timer[:, 1] == 0).sum())
    out['timer']['plant']['callbacks_with_several'] = int((p_timer[:, 1] > 1).sum())
    out.update(loop_latency(plant, controller, scfg.t_p, start, end))
    cpu_pct = dict(cpu['percent_of_one_core'])
    out['cpu_percent'] = cpu_pct
    out['cpu_window_s'] = cpu['window_s']
    out['topic_rates_hz'] = topic_rates(cr.bag_dir, start, end)
    out['executor'] = executor
    out['cpu_us_per_message'] = cpu_per_message(cpu_pct, out['topic_rates_hz'])
    out['deadlines'] = _deadlines(scfg, case, cr.bag_dir, start)
    if live:
        out['live'] = {'received': _live_received(cr.sup.children[LIVE_CLIENT].log_path)}
    return out


def _deadlines(scfg, case: str, bag: Path, start: int) -> Dict[str, Any]:
    """Return the run's deadline verdict as ``rov-depth sil`` judges a case (sil/checks.py)."""
    from .. import topics
    from ..bag import read_series
    from ..sil.checks import deadline_check
    check = deadline_check(scfg, case, read_series(bag, topics.TOPICS), start)
    gap_topic, gap = max(check['streams'].items(), key=lambda kv: kv[1]['gap_s'])
    loops = {n: r for n, r in check['loops_in_window'].items() if r}
    late = max((r['largest_late_ns'] for r in loops.values()), default=0) / 1e6
    return {'budget_ms': check['budget_s'] * 1e3, 'late': check['late'],
            'largest_gap_ms': round(gap['gap_s'] * 1e3, 2), 'largest_gap_topic': gap_topic,
            'latest_tick_ms': round(late, 2)}


def cpu_per_message(cpu_pct: Mapping[str, float], rates: Mapping[str, Mapping[str, float]]
                    ) -> Dict[str, Dict[str, float]]:
    """
    Return the plant's and the controller's CPU per message they take and send [us].

    CPU (% of one core) over the messages per second of their subscriptions and
    publications (rov_depth_control/graph.py; the publishers' rates, from the bag's
    sequence numbers).
    """
    from .. import graph
    out: Dict[str, Dict[str, float]] = {}
    for node in ('plant', 'controller'):
        n_in = sum(rates.get(t, {}).get('published', 0.0) for t in graph.subscriptions(node))
        n_out = sum(rates.get(t, {}).get('published', 0.0) for t in graph.publications(node))
        if node in cpu_pct and n_in + n_out > 0:
            out[node] = {'messages_per_s': round(n_in + n_out, 1),
                         'in_per_s': round(n_in, 1), 'out_per_s': round(n_out, 1),
                         'cpu_us': round(1e4 * cpu_pct[node] / (n_in + n_out), 1)}
    return out


# ------------------------------------------------------------------ the whole run


def run_bench(cfg: BenchConfig, progress=None) -> Dict[str, Any]:
    """Baselines, then the graph; writes DIR/bench.json and DIR/bench.md, returns the doc."""
    from ..sil.progress import Progress
    progress = progress or Progress()
    cfg.out.mkdir(parents=True, exist_ok=True)
    machine = machine_info()
    machine['loadavg_before'] = loadavg()
    t0 = time.monotonic()
    baseline = run_baselines(cfg, progress)
    watched = f'{cfg.executors[0]}+live'
    live_first = run_graph(cfg, progress, cfg.executors[0], live=True) \
        if cfg.live == 'before' else None
    # The first executor's run stays the first of the doc: the one the others are against.
    graphs = {kind: run_graph(cfg, progress, kind) for kind in cfg.executors}
    if cfg.live == 'after':  # right after the run it is compared with
        graphs[watched] = run_graph(cfg, progress, cfg.executors[0], live=True)
    elif live_first is not None:
        graphs[watched] = live_first
    machine['loadavg_after'] = loadavg()
    sc = cfg.scenario
    doc: Dict[str, Any] = {
        'machine': machine,
        'config': {'estimator': cfg.estimator, 'duration_s': cfg.duration,
                   'plant_rate_hz': sc['plant_rate'], 'control_rate_hz': sc['control_rate'],
                   'late_factor': LATE_FACTOR, 'sched_fifo': list(cfg.fifo),
                   'executors': list(cfg.executors), 'live': cfg.live or None,
                   'baseline_warmup_s': WARMUP_S,
                   'params_file': str(cfg.sil.source_params_file)
                   if cfg.sil.source_params_file else None},
        # The first executor's run (today's own loops by default), and every run by executor.
        'graph': graphs[cfg.executors[0]],
        'graphs': graphs,
        'baseline': baseline,
        'wall_time_s': round(time.monotonic() - t0, 1),
    }
    doc['verdict'] = verdict(doc)
    (cfg.out / 'bench.json').write_text(json.dumps(doc, indent=2) + '\n')
    (cfg.out / 'bench.md').write_text(markdown(doc))
    return doc
