"""Benchmark of the node graph (``rov-depth bench``): loop timing, latency, CPU, rates.

Not a test: it measures, on this machine, in one run, each figure beside a
baseline taken in the same run, never concurrently with the graph:

* **Timer periods** of the plant (``plant_rate``) and of the controller
  (``control_rate``): the time between consecutive timer callbacks, read in the
  callback (``get_clock().now()``, the value the node itself stamps with).
  Baseline: a bare rclpy node with one timer at the same rate, alone (the
  ``timer`` entry point below). A tick is *late* when its period exceeds
  :data:`LATE_FACTOR` times the nominal one.
* **Loop latency**: from a plant sample's stamp to the arrival at the plant of
  the thrust the controller computed from that sample. It has three parts:
  the sample's trip to the controller, the wait there for the next control tick
  (the controller is timer-driven at ``control_rate`` and takes the latest
  sample, core/schedule.py), and the thrust's trip back. Baseline: a bare
  two-hop round trip of the same message types (PointStamped out,
  WrenchStamped back through an echo process) at ``control_rate``, with the
  graph's QoS (reliable publishers, best-effort subscriptions).
* **d_hat age** at the controller when it uses it (tick time - d_hat stamp).
* **CPU** per process: utime + stime of ``/proc/<pid>/stat`` over the
  measured window, as % of one core; **rates** per topic from the recorder's bag.

Where the graph's numbers come from: the plant and the controller write a
binary timing log when their ``timing_log`` parameter names a file (off by
default; records are :data:`RECORD` rows, see
:class:`rov_depth_control.nodes.common.TimingLog`); the nodes only record
times, every difference is computed here. The graph is started as ``rov-depth
sil`` starts it (:class:`rov_depth_control.sil.CaseRun`: recorder, plant,
estimator, controller, then the trajectory; a private ``ROS_DOMAIN_ID``,
localhost-only discovery), and the window measured is the experiment's:
``duration`` seconds from the first reference sample.

``--sched-fifo plant,controller`` (an experiment, root or CAP_SYS_NICE) puts
every thread of those nodes on SCHED_FIFO once the graph is up: what the
figures become when CPU contention is taken out of their way.

The baseline processes are entry points of this module::

    python -m rov_depth_control.bench timer --rate HZ --duration S --out FILE
    python -m rov_depth_control.bench rt-source --rate HZ --duration S --out FILE
    python -m rov_depth_control.bench rt-echo
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Dict, List, Mapping, Optional, Sequence

PACKAGE = 'rov_depth_control'
LATE_FACTOR = 1.5   # a timer period above 1.5x nominal is a late tick
WARMUP_S = 0.5      # baselines: discarded after the first callback (discovery, caches)
DEFAULT_DURATION = 20.0
DEFAULT_ESTIMATOR = 'rbf_pinv'  # Alg. 3, the heaviest estimator

# Timing log rows: (kind, a, b, c), int64 little-endian. Kinds and fields:
#   TIMER     plant timer callback      (now_ns, samples published, stamp of the newest one)
#   THRUST_IN plant receives a thrust   (thrust stamp, receive time, 0)
#   TICK      controller timer tick     (tick_ns = thrust stamp, stamp of the state used
#                                        or -1, stamp of the d_hat used or -1)
#   STATE_IN  controller gets a state   (sample stamp, middleware reception time (or the
#                                        callback's time if none), 0 depth / 1 velocity)
#   ECHO_IN   rt-source receives echo   (stamp of the PointStamped sent, receive time, 0)
#   CPU       a baseline's own CPU      (CPU time [ns], wall time [ns], 0) over its window
# Kept equal to nodes/common.py TimingLog (checked in test_bench).
TIMER, THRUST_IN, TICK, STATE_IN, ECHO_IN, CPU = 1, 2, 3, 4, 5, 6
RT_OUT_TOPIC = '/bench/round_trip/out'
RT_BACK_TOPIC = '/bench/round_trip/back'


class BenchError(RuntimeError):
    """The benchmark could not produce its figures; one line saying why."""


# ------------------------------------------------------------------ timing logs


def read_log(path: Path):
    """A timing log as an (n, 4) int64 array of (kind, a, b, c); a torn last row is dropped."""
    import numpy as np
    raw = Path(path).read_bytes()
    n = len(raw) // 32
    return np.frombuffer(raw[:n * 32], dtype='<i8').reshape(n, 4)


def rows(log, kind: int):
    """The (a, b, c) columns of the rows of one kind."""
    return log[log[:, 0] == kind, 1:]


def _write_rows(path: Path, data: Sequence[Sequence[int]]) -> None:
    import numpy as np
    arr = np.asarray(data, dtype='<i8').reshape(-1, 4)
    tmp = Path(str(path) + '.tmp')
    tmp.write_bytes(arr.tobytes())
    os.replace(tmp, path)


# ------------------------------------------------------------------ statistics


def period_stats(times_ns, nominal_ns: int) -> Dict[str, Any]:
    """Periods between consecutive callback times: mean, p50, p99, max [ms], late ticks."""
    import numpy as np
    t = np.sort(np.asarray(times_ns, dtype=np.int64))
    d = np.diff(t) / 1e6
    nominal = nominal_ns / 1e6
    if d.size == 0:
        return {'count': 0, 'nominal_ms': nominal}
    late = int((d > LATE_FACTOR * nominal).sum())
    return {'count': int(d.size), 'nominal_ms': nominal,
            'mean_ms': round(float(d.mean()), 4), 'p50_ms': round(float(np.percentile(d, 50)), 4),
            'p99_ms': round(float(np.percentile(d, 99)), 4), 'max_ms': round(float(d.max()), 4),
            'min_ms': round(float(d.min()), 4), 'late': late,
            'late_pct': round(100.0 * late / d.size, 3)}


def latency_stats(lat_ns) -> Dict[str, Any]:
    """p50, p99, max (and mean, min) of latencies [ms]."""
    import numpy as np
    x = np.asarray(lat_ns, dtype=np.float64) / 1e6
    if x.size == 0:
        return {'count': 0}
    return {'count': int(x.size), 'mean_ms': round(float(x.mean()), 4),
            'p50_ms': round(float(np.percentile(x, 50)), 4),
            'p99_ms': round(float(np.percentile(x, 99)), 4), 'max_ms': round(float(x.max()), 4),
            'min_ms': round(float(x.min()), 4)}


def publication_times(plant_log, t_p: int) -> Dict[int, int]:
    """Sample stamp -> time of the plant callback that published it (TIMER rows)."""
    out: Dict[int, int] = {}
    for now, steps, newest in rows(plant_log, TIMER).tolist():
        for i in range(steps):
            out[newest - i * t_p] = now
    return out


def loop_latency(plant_log, controller_log, t_p: int, start_ns: int, end_ns: int
                 ) -> Dict[str, Any]:
    """Loop latency and its parts for the control ticks in [start, end), from the logs.

    Per tick k with a state (not a safe zero output), the thrust stamped t_k is
    matched with its receipt at the plant: loop latency = receipt - stamp of the
    state used. Its parts, which add up to it: the plant's callback that
    published the sample came that long after the sample's stamp
    (``plant_publish``); the sample reached the controller's middleware (the
    later of its depth and velocity messages: a record is usable once both are
    in; ``sample_to_controller``); it waited for the control tick
    (``wait_for_tick``: negative when it arrived between the tick's clock
    reading and the tick's take of the queued inputs); the thrust reached the
    plant (``tick_to_plant``). ``transport`` is the two hops, the analogue of
    the bare round trip.
    """
    ticks = rows(controller_log, TICK)
    ticks = ticks[(ticks[:, 0] >= start_ns) & (ticks[:, 0] < end_ns)]
    with_state = ticks[ticks[:, 1] >= 0]
    thrust_in = rows(plant_log, THRUST_IN)
    recv_of = dict(zip(thrust_in[:, 0].tolist(), thrust_in[:, 1].tolist()))
    published = publication_times(plant_log, t_p)
    arrived: Dict[int, int] = {}
    fields_seen: Dict[int, int] = {}
    for stamp, recv, fld in rows(controller_log, STATE_IN).tolist():
        arrived[stamp] = max(arrived.get(stamp, recv), recv)
        fields_seen[stamp] = fields_seen.get(stamp, 0) | (1 << fld)
    parts: Dict[str, List[int]] = {k: [] for k in (
        'plant_publish', 'sample_to_controller', 'wait_for_tick', 'tick_to_plant', 'transport')}
    total: List[int] = []
    lost = 0
    for tick, state, _dhat in with_state.tolist():
        recv = recv_of.get(tick)
        if recv is None:
            lost += 1
            continue
        total.append(recv - state)
        got = arrived.get(state) if fields_seen.get(state) == 3 else None
        pub = published.get(state)
        if got is None or pub is None:
            continue  # (not seen: the logs cover every sample the controller could use)
        parts['plant_publish'].append(pub - state)
        parts['tick_to_plant'].append(recv - tick)
        parts['sample_to_controller'].append(got - pub)
        parts['wait_for_tick'].append(tick - got)
        parts['transport'].append(got - pub + recv - tick)
    dhat = ticks[ticks[:, 2] >= 0]
    return {
        'loop': latency_stats(total),
        'parts': {k: latency_stats(v) for k, v in parts.items()},
        'd_hat_age': latency_stats(dhat[:, 0] - dhat[:, 2]),
        'ticks': int(ticks.shape[0]), 'ticks_with_state': int(with_state.shape[0]),
        'ticks_with_d_hat': int(dhat.shape[0]), 'thrusts_not_received': lost,
    }


# ------------------------------------------------------------------ machine, CPU


def machine_info() -> Dict[str, Any]:
    """CPU model, cores, OS, Python, rclpy and the RMW implementation."""
    cpu = platform.processor() or 'unknown'
    try:
        with open('/proc/cpuinfo') as f:
            cpu = next(line.split(':', 1)[1].strip() for line in f
                       if line.startswith('model name'))
    except (OSError, StopIteration):
        pass
    info: Dict[str, Any] = {'cpu': cpu, 'cores': os.cpu_count(), 'os': platform.platform(),
                            'python': platform.python_version()}
    try:
        from importlib import metadata
        for dist in ('rclpy', 'ros-rclpy', 'ros-jazzy-rclpy'):
            try:
                info['rclpy'] = metadata.version(dist)
                break
            except metadata.PackageNotFoundError:
                continue
    except ImportError:
        pass
    try:
        import rclpy
        info['rmw'] = rclpy.get_rmw_implementation_identifier()
    except Exception as exc:  # no ROS: the bench cannot run anyway, say what is there
        info['rmw'] = f'unavailable ({type(exc).__name__})'
    return info


def proc_cpu_seconds(pid: int) -> Optional[float]:
    """utime + stime of a process (all its threads) so far [s]; None if gone."""
    try:
        fields = Path(f'/proc/{pid}/stat').read_text().rsplit(')', 1)[1].split()
        return (int(fields[11]) + int(fields[12])) / os.sysconf('SC_CLK_TCK')
    except (OSError, ValueError, IndexError):
        return None


def machine_busy() -> Optional[tuple]:
    """(busy, total) jiffies of all cores from /proc/stat (for the machine's load)."""
    try:
        parts = Path('/proc/stat').read_text().splitlines()[0].split()[1:]
        v = [int(x) for x in parts]
    except (OSError, ValueError, IndexError):
        return None
    idle = v[3] + (v[4] if len(v) > 4 else 0)
    return sum(v) - idle, sum(v)


class CpuMeter:
    """CPU of named processes (and of the whole machine) between :meth:`start` and :meth:`stop`."""

    def __init__(self, pids: Mapping[str, int]):
        self.pids = dict(pids)
        self.t0 = self.c0 = self.m0 = self.own0 = None
        self.result: Dict[str, Any] = {}

    def start(self) -> None:
        self.t0 = time.monotonic()
        self.c0 = {n: proc_cpu_seconds(p) for n, p in self.pids.items()}
        self.m0 = machine_busy()
        self.own0 = time.process_time()

    def stop(self) -> Dict[str, Any]:
        span = time.monotonic() - self.t0
        out: Dict[str, Any] = {}
        for name, pid in self.pids.items():
            c1 = proc_cpu_seconds(pid)
            if c1 is not None and self.c0.get(name) is not None and span > 0:
                out[name] = round(100.0 * (c1 - self.c0[name]) / span, 1)
        out['orchestrator'] = round(100.0 * (time.process_time() - self.own0) / span, 1)
        m1 = machine_busy()
        if m1 is not None and self.m0 is not None and m1[1] > self.m0[1]:
            # All cores together, % of one core: what everything on the machine used.
            out['machine_total'] = round(100.0 * (os.cpu_count() or 1) * (m1[0] - self.m0[0])
                                         / (m1[1] - self.m0[1]), 1)
            # What the rest of the machine took meanwhile (other work competing for the cores).
            out['other_processes'] = round(max(0.0, out['machine_total'] - sum(
                v for k, v in out.items() if k != 'machine_total')), 1)
        self.result = {'percent_of_one_core': out, 'window_s': round(span, 3)}
        return self.result


# ------------------------------------------------------------------ baseline processes


def _init_node(name: str, executor_kind: str = 'single'):
    """rclpy, a node and its executor: SingleThreadedExecutor (what ``rclpy.spin``
    runs, as the nodes do) or, to compare, rclpy's experimental EventsExecutor."""
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    rclpy.init()
    node = rclpy.create_node(name)
    if executor_kind == 'events':
        from rclpy.experimental import EventsExecutor
        executor = EventsExecutor()
    else:
        executor = SingleThreadedExecutor()
    executor.add_node(node)
    return rclpy, node, executor


class _Window:
    """CPU and wall time of this process between :meth:`open` and :meth:`close`."""

    def __init__(self):
        self.cpu0 = self.wall0 = None
        self.row = None

    def open(self) -> None:
        if self.cpu0 is None:
            self.cpu0, self.wall0 = time.process_time_ns(), time.monotonic_ns()

    def close(self) -> None:
        if self.cpu0 is not None:
            self.row = (CPU, time.process_time_ns() - self.cpu0,
                        time.monotonic_ns() - self.wall0, 0)

    def rows(self) -> list:
        return [] if self.row is None else [self.row]


def _spin_until(rclpy, executor, times: List[int], duration: float, window: _Window) -> None:
    """Spin like ``rclpy.spin`` until ``times`` spans warm-up + ``duration`` seconds."""
    end = None
    while rclpy.ok():
        executor.spin_once(timeout_sec=0.1)
        if times and end is None:
            end = times[0] + int((WARMUP_S + duration) * 1e9)
            window.open()
        if end is not None and times[-1] >= end:
            break
    window.close()


def baseline_timer(rate: float, duration: float, out: Path, executor_kind: str = 'single'
                   ) -> int:
    """A bare rclpy timer at ``rate``: the callback only reads the clock (as the plant's
    first statement does). Spun like ``rclpy.spin``; writes TIMER and CPU rows to ``out``
    and prints a one-line summary."""
    from rclpy.executors import ExternalShutdownException
    rclpy, node, executor = _init_node('bench_timer', executor_kind)
    times: List[int] = []
    clock = node.get_clock()
    node.create_timer(1.0 / rate, lambda: times.append(clock.now().nanoseconds))
    window = _Window()
    try:
        _spin_until(rclpy, executor, times, duration, window)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        _write_rows(out, [(TIMER, t, 1, i) for i, t in enumerate(times)] + window.rows())
        node.destroy_node()
        rclpy.try_shutdown()
    stats = period_stats(_after_warmup(times), int(round(1e9 / rate)))
    print(f'timer {rate:g} Hz ({executor_kind} executor): {json.dumps(stats)}, '
          f'cpu {_cpu_percent(out)} % of one core')
    return 0


def baseline_echo(out: Path) -> int:
    """The echo of the bare round trip: every PointStamped back as a WrenchStamped
    with the same header, at once. Runs until SIGINT; writes its CPU over the time
    between the first and the last message to ``out``."""
    from geometry_msgs.msg import PointStamped, WrenchStamped
    from rclpy.executors import ExternalShutdownException

    from .nodes.qos import CONTROL_QOS, PUBLISH_QOS
    rclpy, node, executor = _init_node('bench_echo')
    pub = node.create_publisher(WrenchStamped, RT_BACK_TOPIC, PUBLISH_QOS)
    window = _Window()

    def echo(msg):
        back = WrenchStamped()
        back.header = msg.header
        back.wrench.force.z = msg.point.z
        pub.publish(back)
        window.open()
        window.close()  # (re)closed at every message: the window ends at the last one
    node.create_subscription(PointStamped, RT_OUT_TOPIC, echo, CONTROL_QOS)
    try:
        executor.spin()
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        _write_rows(out, window.rows())
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


def baseline_rt_source(rate: float, duration: float, out: Path, connect_timeout: float = 20.0
                       ) -> int:
    """The source of the bare round trip: a timer at ``rate`` publishes a PointStamped
    stamped with the tick time (as the plant stamps samples); the echo's WrenchStamped
    is timed on receipt (as the plant times thrust). Writes TIMER, ECHO_IN, CPU rows."""
    from geometry_msgs.msg import PointStamped, WrenchStamped
    from rclpy.executors import ExternalShutdownException

    from .nodes.common import ns_to_stamp
    from .nodes.qos import CONTROL_QOS, PUBLISH_QOS
    rclpy, node, executor = _init_node('bench_rt_source')
    pub = node.create_publisher(PointStamped, RT_OUT_TOPIC, PUBLISH_QOS)
    data: List[tuple] = []
    ticks: List[int] = []
    clock = node.get_clock()
    window = _Window()

    def back(msg):
        data.append((ECHO_IN, msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec,
                     time.time_ns(), 0))

    def tick():
        now = clock.now().nanoseconds
        ticks.append(now)
        msg = PointStamped()
        msg.header.stamp = ns_to_stamp(now)
        msg.header.frame_id = 'world_ned'
        msg.point.z = float(len(ticks))
        pub.publish(msg)

    sub = node.create_subscription(WrenchStamped, RT_BACK_TOPIC, back, CONTROL_QOS)
    deadline = time.monotonic() + connect_timeout
    code = 0
    try:
        while pub.get_subscription_count() < 1 or sub.get_publisher_count() < 1:
            if time.monotonic() > deadline:
                print('rt-source: the echo did not connect', file=sys.stderr)
                return 1
            executor.spin_once(timeout_sec=0.05)
        node.create_timer(1.0 / rate, tick)
        _spin_until(rclpy, executor, ticks, duration, window)
        # The replies of the last ticks are still on their way.
        drain = time.monotonic() + 0.2
        while time.monotonic() < drain:
            executor.spin_once(timeout_sec=0.02)
    except (KeyboardInterrupt, ExternalShutdownException):
        code = 130
    finally:
        _write_rows(out, data + [(TIMER, t, 1, i) for i, t in enumerate(ticks)] + window.rows())
        node.destroy_node()
        rclpy.try_shutdown()
    return code


# ------------------------------------------------------------------ the run


@dataclass
class BenchConfig:
    """A validated benchmark run (see :func:`prepare`)."""

    out: Path
    estimator: str
    sil: Any  # sil.SilConfig of the graph run (scenario, executables, bag location)
    timeout: float = 30.0
    fifo: Sequence[str] = ()  # nodes raised to SCHED_FIFO (an experiment; default none)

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
            fifo: Sequence[str] = ()) -> BenchConfig:
    """Validate everything before anything starts; raises ParameterError or
    :class:`~rov_depth_control.sil.SilError` with one line."""
    from . import sil
    from .core import params as core_params
    core_params.validate('estimator', estimator)
    for name in fifo:
        if name not in sil.NODES:
            raise sil.SilError(f"--sched-fifo: unknown node '{name}' (nodes: "
                               f"{', '.join(sil.NODES)})")
    if fifo:
        try:  # refused without root / CAP_SYS_NICE: say so before anything starts
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(1))
            os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
        except (OSError, AttributeError) as exc:
            raise sil.SilError(f'--sched-fifo needs root or CAP_SYS_NICE: '
                               f'{getattr(exc, "strerror", None) or exc}') from None
    scfg = sil.prepare(Path(out) / 'graph', [estimator], params_file, {'duration': duration},
                       timeout=timeout)
    for name in ('bench.json', 'bench.md'):
        if (Path(out) / name).exists():
            raise sil.SilError(f"'{Path(out) / name}' exists already: choose a new --out")
    return BenchConfig(out=Path(out), estimator=estimator, sil=scfg, timeout=timeout,
                       fifo=tuple(fifo))


def _baseline_argv(what: str, *args: str) -> List[str]:
    return [sys.executable, '-m', f'{PACKAGE}.bench', what, *args]


def _run_baseline(cfg: BenchConfig, name: str, procs: Mapping[str, List[str]], main: str,
                  progress) -> Dict[str, int]:
    """Start ``procs`` (the last one is ``main``), wait for ``main`` to end by itself,
    stop the others. Each on its own private domain, as the graph."""
    import domain_coordinator

    from . import sil
    with domain_coordinator.domain_id() as dom:
        sil.use_fastdds_profile(cfg.out / 'logs')
        env = sil.child_env(dom, str(cfg.out.absolute()) + ':bench')
        progress.line(f'bench: baseline {name} ({cfg.duration:g} s) on ROS_DOMAIN_ID {dom}')
        with sil.Supervisor(cfg.out / 'logs' / 'baseline', env) as sup:
            for proc, argv in procs.items():
                sup.start(proc, argv)
            child = sup.children[main]
            child.expected_exit = True  # it ends by itself; its exit code is checked below
            limit = time.monotonic() + cfg.duration + WARMUP_S + cfg.timeout
            while child.poll() is None:
                sup.check()
                if time.monotonic() > limit:
                    raise sil.SilError(f"baseline '{main}' did not end within "
                                       f'{cfg.duration + cfg.timeout:g} s: '
                                       f'{child.last_line() or "no output"}')
                time.sleep(0.05)
            if child.poll() != 0:
                raise sil.SilError(child.failure())
            codes = {}
            for proc in procs:
                codes[proc] = sup.stop(proc)
    return codes


def _cpu_percent(path: Path) -> Optional[float]:
    row = rows(read_log(path), CPU)
    if row.shape[0] == 0 or row[0, 1] <= 0:
        return None
    return round(100.0 * row[0, 0] / row[0, 1], 1)


def _after_warmup(times):
    import numpy as np
    t = np.asarray(times, dtype=np.int64)
    return t[t >= t[0] + int(WARMUP_S * 1e9)] if t.size else t


def run_baselines(cfg: BenchConfig, progress) -> Dict[str, Any]:
    """The bare timers at the plant's and the controller's rates, then the bare round trip."""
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
        out['timer'][role] = period_stats(_after_warmup(rows(read_log(path), TIMER)[:, 0]),
                                          period)
        out['cpu_percent'][f'timer_{rate:g}Hz'] = _cpu_percent(path)
    src, echo = d / 'baseline_rt_source.bin', d / 'baseline_rt_echo.bin'
    rate = cfg.scenario['control_rate']
    _run_baseline(cfg, f'round trip at {rate:g} Hz', {
        'rt_echo': _baseline_argv('rt-echo', '--out', str(echo)),
        'rt_source': _baseline_argv('rt-source', '--rate', repr(float(rate)), '--duration', dur,
                                    '--out', str(src))}, 'rt_source', progress)
    log = read_log(src)
    ticks = _after_warmup(rows(log, TIMER)[:, 0])
    back = rows(log, ECHO_IN)
    back = back[back[:, 0] >= (ticks[0] if ticks.size else 0)]
    out['round_trip'] = latency_stats(back[:, 1] - back[:, 0])
    out['round_trip']['sent'] = int(ticks.size)
    out['round_trip']['rate_hz'] = float(rate)
    out['cpu_percent']['rt_source'] = _cpu_percent(src)
    out['cpu_percent']['rt_echo'] = _cpu_percent(echo)
    return out


FIFO_PRIORITY = 10


def set_fifo(pid: int, priority: int = FIFO_PRIORITY) -> int:
    """SCHED_FIFO for every thread of a process (the executor's and the middleware's);
    returns how many threads. The kernel's RT throttling (95 % of each second) stays."""
    n = 0
    for task in Path(f'/proc/{pid}/task').iterdir():
        try:
            os.sched_setscheduler(int(task.name), os.SCHED_FIFO, os.sched_param(priority))
            n += 1
        except ProcessLookupError:
            continue
    return n


def topic_rates(bag_dir: Path, start_ns: int, end_ns: int) -> Dict[str, Dict[str, float]]:
    """Messages per second per recorded topic over the window (by header stamp):
    ``published`` from the publisher's sequence numbers the recorder stored (first
    to last in the window), ``recorded`` what the bag holds."""
    from mcap.reader import make_reader
    span = (end_ns - start_ns) / 1e9
    seqs: Dict[str, List[int]] = {}
    for path in sorted(Path(bag_dir).glob('*.mcap')):
        with open(path, 'rb') as f:
            for _schema, channel, message in make_reader(f).iter_messages():
                if start_ns <= message.publish_time < end_ns:
                    seqs.setdefault(channel.topic, []).append(message.sequence)
    out = {}
    for topic in sorted(seqs):
        q = seqs[topic]
        out[topic] = {'published': round((max(q) - min(q) + 1) / span, 1),
                      'recorded': round(len(q) / span, 1)}
    return out


def run_graph(cfg: BenchConfig, progress) -> Dict[str, Any]:
    """The node graph as ``rov-depth sil`` runs it, with the plant's and the
    controller's timing logs on; the figures over the experiment's window."""
    import domain_coordinator

    from . import sil
    scfg, case = cfg.sil, cfg.estimator
    d = cfg.out / 'timing'
    d.mkdir(parents=True, exist_ok=True)
    logs = {'plant': d / 'plant.bin', 'controller': d / 'controller.bin'}
    sil.write_params_file(scfg.params_file, scfg.scenario)
    extra = {name: {'timing_log': str(path)} for name, path in logs.items()}
    with domain_coordinator.domain_id() as dom:
        progress.line(f'bench: node graph ({case}, {cfg.duration:g} s, with the recorder) '
                      f'on ROS_DOMAIN_ID {dom}')
        cr = sil.CaseRun(scfg, case, dom, progress, extra_params=extra)
        with cr:
            cr.start_graph()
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
    return out


def _fmt(stats: Mapping[str, Any], keys: Sequence[str]) -> str:
    if not stats or not stats.get('count'):
        return 'n/a'
    return ' / '.join(f'{stats[k]:.3f}' for k in keys)


def _late(stats: Mapping[str, Any]) -> str:
    if not stats or not stats.get('count'):
        return 'n/a'
    return f"{stats['late']} of {stats['count']} ({stats['late_pct']:.2f} %)"


def verdict(doc: Mapping[str, Any]) -> Dict[str, Any]:
    """The two done-when bounds of the benchmark's issue, computed from the figures."""
    plant = doc['graph']['timer']['plant']
    nominal = plant['nominal_ms']
    loop = doc['graph']['loop']
    transport = doc['graph']['parts']['transport']
    bare = doc['baseline']['round_trip']
    out: Dict[str, Any] = {
        'plant_p99_period_ms': plant.get('p99_ms'),
        'plant_p99_within_0.5ms': (plant.get('count', 0) > 0
                                   and abs(plant['p99_ms'] - nominal) <= 0.5)}
    if loop.get('count') and bare.get('count'):
        out['loop_p99_over_bare_p99'] = round(loop['p99_ms'] / bare['p99_ms'], 3)
        out['loop_p99_within_1.5x_bare'] = loop['p99_ms'] <= 1.5 * bare['p99_ms']
        if transport.get('count'):
            out['transport_p99_over_bare_p99'] = round(transport['p99_ms'] / bare['p99_ms'], 3)
            out['transport_p99_within_1.5x_bare'] = transport['p99_ms'] <= 1.5 * bare['p99_ms']
    return out


def markdown(doc: Mapping[str, Any]) -> str:
    """The short report: machine, then graph vs baseline per measure."""
    m, g, b, v = doc['machine'], doc['graph'], doc['baseline'], doc['verdict']
    cfg = doc['config']
    per = ('mean_ms', 'p50_ms', 'p99_ms', 'max_ms')
    lat = ('p50_ms', 'p99_ms', 'max_ms')
    lines = [
        f"# rov-depth bench: {cfg['estimator']}, {cfg['duration_s']:g} s"
        + (f", SCHED_FIFO for {', '.join(cfg['sched_fifo'])}" if cfg.get('sched_fifo') else ''),
        '',
        f"Machine: {m['cpu']}, {m['cores']} cores, {m['os']}; Python {m['python']}, "
        f"rclpy {m.get('rclpy', '?')}, {m.get('rmw', '?')}; load average "
        f"{m.get('loadavg_before', '?')} before, {m.get('loadavg_after', '?')} after.",
        '',
        '| measure [ms] | node graph (+ recorder) | baseline (alone) |',
        '| --- | --- | --- |',
    ]
    for role, rate in (('plant', cfg['plant_rate_hz']), ('controller', cfg['control_rate_hz'])):
        gs, bs = g['timer'][role], b['timer'][role]
        lines.append(f"| {role} timer period ({rate:g} Hz) mean / p50 / p99 / max | "
                     f"{_fmt(gs, per)} | {_fmt(bs, per)} |")
        lines.append(f"| {role} late ticks (period > {LATE_FACTOR:g} x "
                     f"{gs['nominal_ms']:g} ms) | {_late(gs)} | {_late(bs)} |")
        if 'callbacks_without_sample' in gs:
            lines.append(f"| plant callbacks publishing no sample / several | "
                         f"{gs['callbacks_without_sample']} / {gs['callbacks_with_several']} | |")
    rt = b['round_trip']
    lines += [
        f"| loop latency, sample stamp -> thrust at plant, p50 / p99 / max | "
        f"{_fmt(g['loop'], lat)} | bare round trip: {_fmt(rt, lat)} |",
        f"| - sample stamp -> plant callback publishing it | "
        f"{_fmt(g['parts']['plant_publish'], lat)} | |",
        f"| - published -> received at the controller | "
        f"{_fmt(g['parts']['sample_to_controller'], lat)} | |",
        f"| - wait for the control tick | {_fmt(g['parts']['wait_for_tick'], lat)} | |",
        f"| - tick -> thrust at the plant | {_fmt(g['parts']['tick_to_plant'], lat)} | |",
        f"| - the two hops (published -> received + tick -> plant) | "
        f"{_fmt(g['parts']['transport'], lat)} | bare round trip: {_fmt(rt, lat)} |",
        f"| d_hat age at the controller when used, p50 / p99 / max | "
        f"{_fmt(g['d_hat_age'], lat)} | |",
        '',
        '| CPU [% of one core] | |',
        '| --- | --- |',
    ]
    for name, val in g['cpu_percent'].items():
        lines.append(f'| {name} | {val} |')
    for name, val in b['cpu_percent'].items():
        lines.append(f'| baseline {name} | {val} |')
    lines += ['', '| topic | messages/s published | recorded |', '| --- | --- | --- |']
    for topic, rate in g['topic_rates_hz'].items():
        lines.append(f"| {topic} | {rate['published']:g} | {rate['recorded']:g} |")
    ok = {True: 'holds', False: 'does not hold'}
    lines += ['',
              f"Plant p99 period within 0.5 ms of {g['timer']['plant']['nominal_ms']:g} ms: "
              f"{ok[v['plant_p99_within_0.5ms']]} (p99 {v['plant_p99_period_ms']} ms)."]
    if 'loop_p99_within_1.5x_bare' in v:
        lines.append(f"Loop latency p99 <= 1.5 x bare round trip p99: "
                     f"{ok[v['loop_p99_within_1.5x_bare']]} "
                     f"(ratio {v['loop_p99_over_bare_p99']}); without the wait for the tick: "
                     f"{ok[v.get('transport_p99_within_1.5x_bare', False)]} "
                     f"(ratio {v.get('transport_p99_over_bare_p99')}).")
    return '\n'.join(lines) + '\n'


def _loadavg() -> Optional[str]:
    try:
        return ' '.join(Path('/proc/loadavg').read_text().split()[:3])
    except OSError:
        return None


def run_bench(cfg: BenchConfig, progress=None) -> Dict[str, Any]:
    """Baselines, then the graph; writes DIR/bench.json and DIR/bench.md, returns the doc."""
    from . import sil
    progress = progress or sil.Progress()
    cfg.out.mkdir(parents=True, exist_ok=True)
    machine = machine_info()
    machine['loadavg_before'] = _loadavg()
    t0 = time.monotonic()
    baseline = run_baselines(cfg, progress)
    graph = run_graph(cfg, progress)
    machine['loadavg_after'] = _loadavg()
    sc = cfg.scenario
    doc: Dict[str, Any] = {
        'machine': machine,
        'config': {'estimator': cfg.estimator, 'duration_s': cfg.duration,
                   'plant_rate_hz': sc['plant_rate'], 'control_rate_hz': sc['control_rate'],
                   'late_factor': LATE_FACTOR, 'sched_fifo': list(cfg.fifo),
                   'baseline_warmup_s': WARMUP_S,
                   'params_file': str(cfg.sil.source_params_file)
                   if cfg.sil.source_params_file else None},
        'graph': graph,
        'baseline': baseline,
        'wall_time_s': round(time.monotonic() - t0, 1),
    }
    doc['verdict'] = verdict(doc)
    (cfg.out / 'bench.json').write_text(json.dumps(doc, indent=2) + '\n')
    (cfg.out / 'bench.md').write_text(markdown(doc))
    return doc


def _main(argv: Optional[Sequence[str]] = None) -> int:
    parser = argparse.ArgumentParser(prog='python -m rov_depth_control.bench',
                                     description='baseline processes of rov-depth bench')
    sub = parser.add_subparsers(dest='what', required=True)
    for name in ('timer', 'rt-source'):
        p = sub.add_parser(name)
        p.add_argument('--rate', type=float, required=True)
        p.add_argument('--duration', type=float, required=True)
        p.add_argument('--out', type=Path, required=True)
    sub.add_parser('rt-echo').add_argument('--out', type=Path, required=True)
    sub.choices['timer'].add_argument('--executor', choices=('single', 'events'),
                                      default='single')
    args = parser.parse_args(argv)
    if args.what == 'timer':
        return baseline_timer(args.rate, args.duration, args.out, args.executor)
    if args.what == 'rt-source':
        return baseline_rt_source(args.rate, args.duration, args.out)
    return baseline_echo(args.out)


if __name__ == '__main__':
    raise SystemExit(_main())
