#!/usr/bin/env python3
"""
Long real-time runs that show whether anything is lost: a soak and a long run.

``soak``: N real-time ``rov-depth sil`` runs of one case, each with one busy
core (a spinning process) and late joiners (default-QoS subscribers to
/rov/depth and /rov/thrust that join and leave, with shared memory, as a
user's ``ros2 topic echo`` would); per run, what every stream lost.

``long``: one run of ``--duration`` seconds; every ``--sample`` seconds the
RSS of each process of the graph and the size of the bag; at the end the
growth per minute (a least-squares slope after the first minute) and the
losses.

Both write ``OUT/loss_runs.json`` and ``OUT/loss_runs.md`` (the tables of
docs/results.md). Not part of the test suite: they take minutes to hours.

    .venv/bin/python scripts/loss_runs.py soak --runs 20 --out results/soak
    .venv/bin/python scripts/loss_runs.py long --duration 1800 --out results/long
"""

import argparse
import datetime
import json
import os
from pathlib import Path
import platform
import re
import signal
import subprocess
import sys
import threading
import time

ROOT = Path(__file__).resolve().parents[1]
BIN = Path(sys.executable).parent
JOINER = ROOT / 'test' / 'processes' / 'late_joiner.py'
NODES = ('plant', 'controller', 'estimator', 'trajectory', 'recorder')


def cpu_model() -> str:
    for line in Path('/proc/cpuinfo').read_text().splitlines():
        if line.startswith('model name'):
            return line.split(':', 1)[1].strip()
    return platform.processor() or 'unknown'


def start_sil(out: Path, case: str, duration: float) -> subprocess.Popen:
    return subprocess.Popen([str(BIN / 'rov-depth'), 'sil', '--controllers', case,
                             '--duration', f'{duration:g}', '--out', str(out),
                             '--accept-degraded'],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def read_lines(stream, lines: list, domain: list) -> None:
    """Collect a child's stderr; note the domain of its case when it says it."""
    for line in stream:
        lines.append(line.rstrip('\n'))
        m = re.search(r'starting on ROS_DOMAIN_ID (\d+)', line)
        if m:
            domain.append(int(m.group(1)))


def case_losses(out: Path, case: str) -> dict:
    """Return the case's record and its losses summed over streams (from sil_run.json)."""
    doc = json.loads((out / 'sil_run.json').read_text())
    rec = doc['cases'][case]
    losses = rec.get('losses') or {}
    total = {'lost': 0, 'sequence_gaps': 0, 'middleware_lost': 0, 'unwritten': 0,
             'grid_missing': 0}
    per_topic = {}
    for topic, e in losses.items():
        r, g = e.get('recorder') or {}, e.get('grid') or {}
        per_topic[topic] = e.get('lost')
        total['lost'] += e.get('lost') or 0
        total['sequence_gaps'] += r.get('sequence_gaps', 0)
        total['middleware_lost'] += r.get('middleware_lost', 0)
        total['unwritten'] += r.get('received', 0) - r.get('written', 0)
        total['grid_missing'] += g.get('missing', 0)
    streams = (rec.get('deadlines') or {}).get('streams') or {}
    worst = max(streams.items(), key=lambda kv: kv[1]['gap_s'], default=(None, None))
    counts = rec.get('message_counts') or {}
    return {'status': rec.get('status'), 'losses': total, 'lost_per_topic': per_topic,
            'largest_gap': {'topic': worst[0], 'gap_s': worst[1]['gap_s']} if worst[1] else None,
            'published_vs_bag': {t: [c.get('published'), c.get('bag')]
                                 for t, c in counts.items()},
            'streams': len(losses)}


def soak_run(out: Path, case: str, duration: float, joiners: int) -> dict:
    busy = subprocess.Popen([sys.executable, '-c', 'while True: pass'])
    proc = start_sil(out, case, duration)
    lines, domain = [], []
    reader = threading.Thread(target=read_lines, args=(proc.stderr, lines, domain), daemon=True)
    reader.start()
    joined = []
    try:
        while not domain and proc.poll() is None:
            time.sleep(0.1)
        # Joiners one after another through the run, each for 2 s.
        env = {k: v for k, v in os.environ.items()
               if k not in ('FASTRTPS_DEFAULT_PROFILES_FILE', 'FASTDDS_DEFAULT_PROFILES_FILE')}
        env.update(ROS_DOMAIN_ID=str(domain[0]) if domain else '0',
                   ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')
        gap = (duration + 10.0) / max(1, joiners)
        for _ in range(joiners):
            if proc.poll() is not None:
                break
            joined.append(subprocess.Popen([sys.executable, str(JOINER), 'subscriber',
                                            str(domain[0]), '2'], env=env,
                                           stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
            time.sleep(gap)
        proc.wait(timeout=duration + 300)
    finally:
        busy.kill()
        busy.wait()
        for j in joined:
            try:
                j.wait(timeout=30)
            except subprocess.TimeoutExpired:
                j.kill()
        if proc.poll() is None:
            proc.send_signal(signal.SIGINT)
            proc.wait(timeout=120)
        reader.join(timeout=10)
    result = {'exit_code': proc.returncode, 'joiners': len(joined),
              'stderr_tail': lines[-3:]}
    try:
        result.update(case_losses(out, case))
    except (OSError, ValueError, KeyError) as exc:
        result['error'] = f'no record: {exc}'
    return result


def process_rss(root_pid: int) -> dict:
    import psutil
    out = {}
    try:
        procs = psutil.Process(root_pid).children(recursive=True)
    except psutil.Error:
        return out
    for p in procs:
        try:
            cmd = p.cmdline()
            rss = p.memory_info().rss
        except psutil.Error:
            continue
        names = [Path(c).name for c in cmd[:2]]
        name = next((n for n in names if n in NODES), None)
        if name:
            out[name] = rss
    try:
        out['orchestrator'] = psutil.Process(root_pid).memory_info().rss
    except psutil.Error:
        pass
    return out


def slope_per_minute(samples: list, key, end_s: float) -> float:
    """
    Least-squares slope of key(sample) over time [per minute], from 60 s to ``end_s``.

    After the run (``end_s``) the orchestrator reads the bag: not the run's growth.
    """
    pts = [(s['t_s'] / 60.0, key(s)) for s in samples
           if 60 <= s['t_s'] <= end_s and key(s) is not None]
    if len(pts) < 2:
        return float('nan')
    n = len(pts)
    mx = sum(x for x, _ in pts) / n
    my = sum(y for _, y in pts) / n
    sxx = sum((x - mx) ** 2 for x, _ in pts)
    return sum((x - mx) * (y - my) for x, y in pts) / sxx if sxx else float('nan')


def long_run(out: Path, case: str, duration: float, period: float) -> dict:
    proc = start_sil(out, case, duration)
    lines, domain = [], []
    reader = threading.Thread(target=read_lines, args=(proc.stderr, lines, domain), daemon=True)
    reader.start()
    samples, t_start = [], None
    try:
        while proc.poll() is None:
            time.sleep(period)
            rss = process_rss(proc.pid)
            if t_start is None:
                if 'trajectory' not in rss:
                    continue  # the run proper starts with the trajectory
                t_start = time.monotonic()
            bag = sum(p.stat().st_size for p in (out / case).glob('*.mcap'))
            load = os.getloadavg()[0]
            samples.append({'t_s': round(time.monotonic() - t_start, 1), 'rss': rss,
                            'bag_bytes': bag, 'load1': load})
    finally:
        if proc.poll() is None:
            proc.send_signal(signal.SIGINT)
            proc.wait(timeout=120)
        reader.join(timeout=10)
    growth = {n: slope_per_minute(samples, lambda s, n=n: s['rss'].get(n), duration)
              for n in NODES + ('orchestrator',)}
    result = {'exit_code': proc.returncode, 'samples': samples, 'stderr_tail': lines[-3:],
              'rss_growth_bytes_per_min': growth,
              'bag_bytes_per_min': slope_per_minute(samples, lambda s: s['bag_bytes'], duration)}
    try:
        result.update(case_losses(out, case))
    except (OSError, ValueError, KeyError) as exc:
        result['error'] = f'no record: {exc}'
    return result


def soak_table(runs: list) -> str:
    rows = ['| run | exit | status | streams | lost | sequence gaps | middleware lost | '
            'received, not written | grid samples missing (skipped ticks) | largest gap |',
            '|---|---|---|---|---|---|---|---|---|---|']
    for i, r in enumerate(runs, 1):
        loss = r.get('losses', {})
        gap = r.get('largest_gap') or {}
        status = (r.get('status') or r.get('error') or '?')
        status = 'ok' if status == 'ok' else status.split(':')[0]
        rows.append(f"| {i} | {r['exit_code']} | {status} | {r.get('streams', '-')} | "
                    f"{loss.get('lost', '-')} | {loss.get('sequence_gaps', '-')} | "
                    f"{loss.get('middleware_lost', '-')} | {loss.get('unwritten', '-')} | "
                    f"{loss.get('grid_missing', '-')} | "
                    + (f"{gap['topic']} {gap['gap_s'] * 1e3:.1f} ms |" if gap else '- |'))
    return '\n'.join(rows) + '\n'


def long_table(r: dict) -> str:
    by_min = {}
    for s in r['samples']:
        by_min.setdefault(int(s['t_s'] // 60), s)
    names = [n for n in NODES + ('orchestrator',)
             if any(n in s['rss'] for s in r['samples'])]
    rows = ['| minute | ' + ' | '.join(f'{n} RSS [MiB]' for n in names)
            + ' | bag [MiB] | load (1 min) |',
            '|---' * (len(names) + 3) + '|']
    for m, s in sorted(by_min.items()):
        rows.append(f'| {m} | ' + ' | '.join(
            f"{s['rss'][n] / 2 ** 20:.1f}" if n in s['rss'] else '-' for n in names)
            + f" | {s['bag_bytes'] / 2 ** 20:.1f} | {s['load1']:.2f} |")
    g = r['rss_growth_bytes_per_min']
    rows.append('| growth per minute | ' + ' | '.join(
        f'{g[n] / 2 ** 10:+.1f} KiB' for n in names)
        + f" | {r['bag_bytes_per_min'] / 2 ** 20:.2f} MiB | |")
    return '\n'.join(rows) + '\n'


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    ap.add_argument('mode', choices=('soak', 'long'))
    ap.add_argument('--out', type=Path, required=True)
    ap.add_argument('--case', default='none')
    ap.add_argument('--runs', type=int, default=20)
    ap.add_argument('--duration', type=float, default=None,
                    help='seconds per run (soak: the scenario default 40; long: 1800)')
    ap.add_argument('--joiners', type=int, default=8, help='late joiners per soak run')
    ap.add_argument('--sample', type=float, default=10.0, help='long: sampling period [s]')
    args = ap.parse_args()
    if args.out.exists():
        print(f'loss_runs: error: {args.out} exists; choose a new --out', file=sys.stderr)
        return 2
    args.out.mkdir(parents=True)
    meta = {'mode': args.mode, 'case': args.case, 'cpu': cpu_model(),
            'cpus': os.cpu_count(), 'started_utc': datetime.datetime.utcnow().isoformat() + 'Z',
            'command': ' '.join(sys.argv)}
    if args.mode == 'soak':
        duration = args.duration or 40.0
        runs = []
        for i in range(args.runs):
            r = soak_run(args.out / f'run{i + 1:02d}', args.case, duration, args.joiners)
            runs.append(r)
            print(f"run {i + 1}: exit {r['exit_code']}, {r.get('status')}, "
                  f"losses {r.get('losses')}", flush=True)
        doc = dict(meta, duration=duration, runs=runs)
        table = soak_table(runs)
    else:
        duration = args.duration or 1800.0
        r = long_run(args.out / 'run', args.case, duration, args.sample)
        doc = dict(meta, duration=duration, **r)
        table = long_table(r)
        print(f"exit {r['exit_code']}, {r.get('status')}, losses {r.get('losses')}", flush=True)
    doc['ended_utc'] = datetime.datetime.utcnow().isoformat() + 'Z'
    (args.out / 'loss_runs.json').write_text(json.dumps(doc, indent=2, default=str) + '\n')
    (args.out / 'loss_runs.md').write_text(
        f"{meta['command']}\n\n{meta['cpu']} ({meta['cpus']} CPUs), {meta['started_utc']} to "
        f"{doc['ended_utc']}\n\n{table}")
    print(table)
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
