"""
Checks of a case and what they say.

Sample grids and sequence numbers of the bags, deadlines (real time), which node stalled
(lockstep), and the warnings.
"""

from __future__ import annotations

import math
import signal
from typing import Any, Dict, List, Mapping, Optional, Sequence

from .config import SilConfig
from .graph import LOOP_NODES, PUBLISHES
from .processes import describe_exit, Supervisor
from .. import deadlines, topics
from ..core import schedule


def grid_check(stamp_ns, period_ns: int) -> Dict[str, int]:
    """
    Check samples on a fixed grid: how many the span holds vs. how many there are.

    A missed message shows as a gap; a second publisher (cross-talk) as
    duplicates or off-grid stamps.
    """
    import numpy as np
    s = np.asarray(stamp_ns, dtype=np.int64)
    if s.size == 0:
        return {'count': 0, 'span_samples': 0, 'missing': 0, 'duplicates': 0, 'off_grid': 0}
    d = np.diff(s)
    steps = np.rint(d / period_ns).astype(np.int64)
    return {'count': int(s.size), 'span_samples': int(round((s[-1] - s[0]) / period_ns)) + 1,
            'missing': int(np.clip(steps - 1, 0, None).sum()),
            'duplicates': int((d <= 0).sum()),
            'off_grid': int((np.abs(d - steps * period_ns) > period_ns // 100).sum())}


def sequence_check(seqs: Sequence[int]) -> Dict[str, Any]:
    """
    Return the first/last sequence number and the numbers missing in between.

    0 = nothing missed; a number seen twice means two publishers, i.e. cross-talk or a restart.
    """
    import numpy as np
    q = np.asarray(seqs, dtype=np.int64)
    if q.size == 0:
        return {'first_seq': None, 'last_seq': None, 'seq_gaps': 0, 'seq_repeats': 0}
    d = np.diff(q)
    return {'first_seq': int(q[0]), 'last_seq': int(q[-1]),
            'seq_gaps': int(np.clip(d - 1, 0, None).sum()), 'seq_repeats': int((d <= 0).sum())}


def lockstep_shortfall(cfg: SilConfig, counts: Mapping[str, int]) -> List[str]:
    """
    'topic: n of N messages' for each analysed topic a lockstep bag lacks messages of.

    A lockstep run publishes exactly one message per plant sample on the plant's
    topics and one per control tick on the others. The other recorded topics
    have no fixed count (the status: one per change of mode) and are not checked.
    """
    want = {t: cfg.n_ticks for t in topics.TOPICS}
    want.update({t: cfg.n_samples for t in PUBLISHES['plant'] if t in topics.TOPICS})
    return [f'{t} {counts.get(t, 0)} of {n} messages' for t, n in want.items()
            if counts.get(t, 0) != n]


def stalled_nodes(last: Mapping[str, Optional[int]], t_p: int, t_c: int) -> List[str]:
    """
    Lockstep: the nodes that have every input of their next output but did not produce it.

    ``last`` maps 'plant', 'controller', 'estimator', 'trajectory' to the index
    of their last output seen (plant sample j, control tick k; None: none yet).
    The inputs are those of the lockstep nodes (:mod:`rov_depth_control.core.schedule`): the
    plant's step j -> j+1 applies the thrust of ``tick_for_step(j)`` (sample 0
    needs nothing); tick k of the controller uses sample ``sample_for_tick(k)``,
    ref k and the estimate of tick k - 1; the estimator runs for tick k on that
    sample and ref k; the trajectory publishes refs up to
    ``LOCKSTEP_REFERENCE_AHEAD`` at start and up to k + 1 + that on the thrust
    of tick k.
    """
    def have(node, idx):
        return idx < 0 or (last.get(node) is not None and last[node] >= idx)

    def nxt(node):
        return 0 if last.get(node) is None else last[node] + 1

    out = []
    j = nxt('plant')
    if j == 0 or have('controller', schedule.tick_for_step(j - 1, t_p, t_c)):
        out.append('plant')
    k = nxt('estimator')
    if have('plant', schedule.sample_for_tick(k, t_p, t_c)) and have('trajectory', k):
        out.append('estimator')
    k = nxt('controller')
    if (have('plant', schedule.sample_for_tick(k, t_p, t_c)) and have('trajectory', k)
            and have('estimator', k - 1)):
        out.append('controller')
    if have('controller', nxt('trajectory') - 1 - schedule.LOCKSTEP_REFERENCE_AHEAD):
        out.append('trajectory')
    return out


def deadline_check(cfg: SilConfig, case: str, series: Mapping[str, Any], start_ns: int
                   ) -> Dict[str, Any]:
    """
    Return the case's deadline evidence.

    The loops' own records and each analysed stream's largest stamp gap in the Table 1 window;
    ``late`` lists what exceeded the budget.
    """
    periods = {t: (cfg.t_p if t in PUBLISHES['plant'] else cfg.t_c) for t in topics.TOPICS}
    end_ns = start_ns + cfg.n_ticks * cfg.t_c
    gaps = deadlines.stream_gaps(series, periods, start_ns, end_ns)
    log_dir = cfg.out / 'logs' / case
    loops = {n: deadlines.read_loop_report(log_dir / f'{n}.loop.json') for n in LOOP_NODES}
    window = {n: deadlines.in_window(r, start_ns, end_ns) if r is not None else None
              for n, r in loops.items()}
    late = deadlines.verdict(gaps, window, start_ns)
    # No record means no evidence that the loop kept its deadlines.
    late += [f'{n} wrote no deadline record' for n, r in loops.items() if r is None]
    for rec in loops.values():
        if rec is not None:
            rec.pop('late', None)  # kept in the node's own file; the window's is below
    return {'budget_s': deadlines.BUDGET_S, 'streams': gaps, 'loops': loops,
            'loops_in_window': window, 'late': late}


def deadline_summary(run_doc: Mapping[str, Any]) -> List[str]:
    """One line per real-time case: its largest stream gap and its latest loop tick."""
    out = []
    for case, rec in run_doc['cases'].items():
        d = rec.get('deadlines')
        if not d:
            continue
        topic, gap = max(d['streams'].items(), key=lambda kv: kv[1]['gap_s'])
        loops = {n: r for n, r in d.get('loops_in_window', d['loops']).items() if r}
        text = (f"sil {case}: largest gap {topic} {gap['gap_s'] * 1e3:.1f} ms "
                f"({gap['periods']:.1f} periods) at t = {gap['at_s']:.2f} s")
        if loops:
            node, r = max(loops.items(), key=lambda kv: kv[1]['largest_late_ns'])
            text += (f", latest tick {node} {r['largest_late_ns'] / 1e6:.1f} ms late"
                     if r['largest_late_ns'] else ', no tick later than one period')
            steal = r.get('largest_late_steal_ns', 0) / 1e6
            text += f" ({steal:.1f} ms of it the hypervisor's steal)" if steal >= 0.1 else ''
        out.append(text + ('' if rec.get('status') == 'ok' else ' - ' + rec['status']))
    return out


def realtime_warnings(cfg: SilConfig, run_doc: Mapping[str, Any]) -> List[str]:
    """One line per case whose loops ran more than 5 % below their rates (CPU-bound)."""
    out = []
    for case, rec in run_doc['cases'].items():
        counts = rec.get('message_counts', {})
        slow = []
        for topic, rate in ((topics.DEPTH, cfg.scenario['plant_rate']),
                            (topics.THRUST, cfg.scenario['control_rate'])):
            got = counts.get(topic, {}).get('rate_hz')
            if got is not None and got < 0.95 * rate:
                slow.append(f'{topic} at {got:g} Hz of {rate:g}')
        if slow:
            out.append(f'sil {case}: warning: not real time ({", ".join(slow)}; CPU shares in '
                       'sil_run.json): Table 1 differs from `rov-depth simulate`; --lockstep '
                       'is exact')
    return out


# A wave's force shifted by a timing error dt is wrong by up to A 2 pi dt / T: at the
# deadline budget that is a tenth of A for T = 2 pi budget / 0.1 (3.1 s at 50 ms).
WAVE_PHASE_TOLERANCE = 0.1


def timing_warnings(scenario: Mapping[str, Any]) -> List[str]:
    """
    Return a line per event of the scenario that real-time timing cannot reproduce.

    The world starts with the reference (the plant holds until t = 0), but a
    command reaches the plant up to the deadline budget late: an event within
    that budget of t = 0, or a wave so fast that the budget shifts its phase
    by more than WAVE_PHASE_TOLERANCE of its amplitude, may give another Table 1
    than ``rov-depth simulate``; lockstep is exact.
    """
    budget = deadlines.BUDGET_S
    out = []
    events = [('payload_pickup_time', scenario.get('payload_pickup_time')),
              ('payload_drop_time', scenario.get('payload_drop_time'))] \
        if scenario.get('payload_force') else []
    if scenario.get('trajectory') == 'steps':
        events += [('setpoint_times', t) for t in scenario.get('setpoint_times', ())]
    for name, t in events:
        if t is not None and 0.0 < t < budget:
            out.append(f'warning: {name} {t:g} s falls within the real-time start-up '
                       f'({budget * 1e3:g} ms deadline budget after t = 0): real-time cells '
                       'may differ from `rov-depth simulate`; --lockstep is exact')
    period = scenario.get('wave_period')
    if scenario.get('wave_force_amplitude') and period and \
            2 * math.pi * budget / period > WAVE_PHASE_TOLERANCE:
        out.append(f'warning: wave_period {period:g} s is short against real-time timing: a '
                   f'{budget * 1e3:g} ms lateness shifts the wave force by up to '
                   f'{2 * math.pi * budget / period:.0%} of its amplitude; --lockstep is exact')
    return out


def stop_warnings(case: str, sup: Supervisor) -> List[str]:
    """Return a line per node that needed more than SIGINT, or ended with an error, at stop."""
    out = []
    for name, child in sup.children.items():
        code, esc = child.poll(), child.escalated()
        if esc:
            out.append(f"sil {case}: warning: node '{name}' needed {esc} to stop")
        elif code not in (0, None, -signal.SIGINT):  # -SIGINT: stopped while starting
            line = child.last_line()
            out.append(f"sil {case}: warning: node '{name}' {describe_exit(code)} when "
                       'stopped' + (f': {line}' if line else ''))
    return out
