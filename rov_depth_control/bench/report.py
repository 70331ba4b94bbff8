"""
The outcome of ``rov-depth bench``.

The verdict on the benchmark's two timing bounds and the markdown report (bench.md).
"""

from __future__ import annotations

from typing import Any, Dict, Mapping, Sequence

from .stats import LATE_FACTOR
from ..deadlines import BUDGET_S

# The standard path (rclpy's executor) replaces a node's own loop where it holds the
# plant's p99 period and the loop latency's p99 within this fraction of the own loop's.
STANDARD_PATH_MARGIN = 0.10


def _fmt(stats: Mapping[str, Any], keys: Sequence[str]) -> str:
    if not stats or not stats.get('count'):
        return 'n/a'
    return ' / '.join(f'{stats[k]:.3f}' for k in keys)


def _late(stats: Mapping[str, Any]) -> str:
    if not stats or not stats.get('count'):
        return 'n/a'
    return f"{stats['late']} of {stats['count']} ({stats['late_pct']:.2f} %)"


def verdict(doc: Mapping[str, Any]) -> Dict[str, Any]:
    """
    Return the benchmark's two timing bounds, computed from the figures.

    The plant's p99 period within 0.5 ms of nominal, and the loop (and its
    transport part) within 1.5 times a bare rclpy round trip's p99.
    """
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
    graphs = doc.get('graphs', {})
    if len(graphs) > 1:
        out['executors'] = compare_executors(graphs, next(iter(graphs)))
    return out


def _ratio(a, b):
    return round(a / b, 3) if a is not None and b else None


def compare_executors(graphs: Mapping[str, Mapping[str, Any]], reference: str
                      ) -> Dict[str, Any]:
    """
    Return each other run's plant p99 period and loop p99 against the ``reference`` run's.

    ``holds``: both within :data:`STANDARD_PATH_MARGIN` of the reference's (or better).
    """
    ref = graphs[reference]
    out: Dict[str, Any] = {}
    for kind, g in graphs.items():
        if kind == reference:
            continue
        period = _ratio(g['timer']['plant'].get('p99_ms'), ref['timer']['plant'].get('p99_ms'))
        loop = _ratio(g['loop'].get('p99_ms'), ref['loop'].get('p99_ms'))
        limit = 1 + STANDARD_PATH_MARGIN
        out[kind] = {'against': reference, 'plant_p99_period_ratio': period,
                     'loop_p99_ratio': loop,
                     'holds': period is not None and loop is not None
                     and period <= limit and loop <= limit}
    return out


def _deadline_cell(g: Mapping[str, Any]) -> str:
    """Return a run's largest stream gap and latest loop tick against the deadline budget."""
    d = g.get('deadlines')
    if not d:
        return 'n/a'
    verdict = 'within' if not d['late'] else f"{len(d['late'])} beyond"
    return f"{d['largest_gap_ms']:g} / {d['latest_tick_ms']:g} ({verdict})"


def executors_table(doc: Mapping[str, Any]) -> list:
    """Return the markdown lines comparing the graph runs, one column per executor."""
    graphs = doc.get('graphs', {})
    if len(graphs) < 2:
        return []
    kinds = list(graphs)
    per = ('p50_ms', 'p99_ms', 'max_ms')
    rows = [
        ('plant period p50 / p99 / max', lambda g: _fmt(g['timer']['plant'], per)),
        ('plant late ticks', lambda g: _late(g['timer']['plant'])),
        ('controller period p50 / p99 / max', lambda g: _fmt(g['timer']['controller'], per)),
        ('loop latency p50 / p99 / max', lambda g: _fmt(g['loop'], per)),
        ('the two hops p50 / p99 / max', lambda g: _fmt(g['parts']['transport'], per)),
        ('CPU % of one core: plant / controller',
         lambda g: f"{g['cpu_percent'].get('plant')} / {g['cpu_percent'].get('controller')}"),
        ('CPU per message taken or sent [us]: plant / controller',
         lambda g: ' / '.join(str(g['cpu_us_per_message'].get(n, {}).get('cpu_us'))
                              for n in ('plant', 'controller'))),
        (f'largest stream gap / latest tick (budget {BUDGET_S * 1e3:g} ms)', _deadline_cell),
        ('CPU % of one core: live node / its client',
         lambda g: f"{g['cpu_percent'].get('live', '-')} / "
                   f"{g['cpu_percent'].get('live_client', '-')}"),
        ('messages the live client received',
         lambda g: str(sum(g['live']['received'].values())) if 'live' in g else '-'),
    ]
    lines = ['', '| plant and controller on [ms] | ' + ' | '.join(kinds) + ' |',
             '| --- |' + ' --- |' * len(kinds)]
    lines += [f'| {name} | ' + ' | '.join(get(graphs[k]) for k in kinds) + ' |'
              for name, get in rows]
    ok = {True: 'holds', False: 'does not hold'}
    for kind, c in doc['verdict'].get('executors', {}).items():
        lines.append('')
        lines.append(f"{kind} against {c['against']}: plant p99 period x"
                     f"{c['plant_p99_period_ratio']}, loop latency p99 x{c['loop_p99_ratio']}; "
                     f'within {STANDARD_PATH_MARGIN:.0%}: {ok[c["holds"]]}.')
    return lines


def markdown(doc: Mapping[str, Any]) -> str:
    """Return the short report: machine, then graph vs baseline per measure."""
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
        lines.append(f'| {role} timer period ({rate:g} Hz) mean / p50 / p99 / max | '
                     f'{_fmt(gs, per)} | {_fmt(bs, per)} |')
        lines.append(f'| {role} late ticks (period > {LATE_FACTOR:g} x '
                     f"{gs['nominal_ms']:g} ms) | {_late(gs)} | {_late(bs)} |")
        if 'callbacks_without_sample' in gs:
            lines.append(f'| plant callbacks publishing no sample / several | '
                         f"{gs['callbacks_without_sample']} / {gs['callbacks_with_several']} | |")
    rt = b['round_trip']
    lines += [
        f'| loop latency, sample stamp -> thrust at plant, p50 / p99 / max | '
        f"{_fmt(g['loop'], lat)} | bare round trip: {_fmt(rt, lat)} |",
        f'| - sample stamp -> plant callback publishing it | '
        f"{_fmt(g['parts']['plant_publish'], lat)} | |",
        f'| - published -> received at the controller | '
        f"{_fmt(g['parts']['sample_to_controller'], lat)} | |",
        f"| - wait for the control tick | {_fmt(g['parts']['wait_for_tick'], lat)} | |",
        f"| - tick -> thrust at the plant | {_fmt(g['parts']['tick_to_plant'], lat)} | |",
        f'| - the two hops (published -> received + tick -> plant) | '
        f"{_fmt(g['parts']['transport'], lat)} | bare round trip: {_fmt(rt, lat)} |",
        f'| d_hat age at the controller when used, p50 / p99 / max | '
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
        lines.append(f'Loop latency p99 <= 1.5 x bare round trip p99: '
                     f"{ok[v['loop_p99_within_1.5x_bare']]} "
                     f"(ratio {v['loop_p99_over_bare_p99']}); without the wait for the tick: "
                     f"{ok[v.get('transport_p99_within_1.5x_bare', False)]} "
                     f"(ratio {v.get('transport_p99_over_bare_p99')}).")
    lines += executors_table(doc)
    return '\n'.join(lines) + '\n'
