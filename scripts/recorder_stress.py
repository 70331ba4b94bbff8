#!/usr/bin/env python3
"""
Stress the recorder alone and count, per topic, what its bag lacks of what was published.

``load``: a publisher in this process sends the graph's stamped topics at the graph's
rates (the plant's at ``plant_rate``, the others at ``control_rate``, stamped
on their grids) to the real ``recorder`` executable, while late joiners
(default-QoS subscriptions to every topic, with shared memory, as ``ros2 topic
echo`` makes) come and go one after another, busy loops take the CPUs, and
the recorder drains every ``--drain`` s into queues of ``--depth``. Each
round: published, in the bag, the recorder's sequence gaps and the
middleware's lost count, the grid's missing samples with their times, and
whether the publisher saw every message acknowledged.

``stop``: ``--recorders`` recorder processes are stopped (SIGSTOP) while
``--backlog`` samples of each topic are published, continued, and once every
message is acknowledged (in their queues) sent SIGINT, which then comes in
the middle of a drain. Each round: what each bag lacks.

    .venv/bin/python scripts/recorder_stress.py load --rounds 10 --seconds 20 --out /tmp/s1
    .venv/bin/python scripts/recorder_stress.py stop --rounds 10 --out /tmp/s2
"""

import argparse
import datetime
import json
import os
from pathlib import Path
import signal
import subprocess
import sys
import time

ROOT = Path(__file__).resolve().parents[1]
BIN = Path(sys.executable).parent
JOINER = ROOT / 'test' / 'processes' / 'late_joiner.py'


def publish(node, pubs, rates, seconds, stall=None):
    """Publish on the grid for ``seconds``; return the count per topic."""
    from rov_depth_control.cdr import encode
    periods = {t: int(round(1e9 / r)) for t, r in rates.items()}
    counts = dict.fromkeys(pubs, 0)
    t0 = time.monotonic_ns()
    stalled = False
    while True:
        now = time.monotonic_ns() - t0
        if now >= seconds * 1e9:
            return counts
        if stall and not stalled and now >= stall[0] * 1e9:
            stall[2](signal.SIGSTOP)
            stalled = True
        if stall and stalled is True and now >= (stall[0] + stall[1]) * 1e9:
            stall[2](signal.SIGCONT)
            stalled = None
        due = min((counts[t] * periods[t], t) for t in pubs)
        if due[0] > now:
            time.sleep((due[0] - now) / 1e9)
            continue
        topic = due[1]
        pubs[topic].publish(encode(topic, 10 ** 12 + due[0], float(counts[topic])))
        counts[topic] += 1


def one_round(out: Path, domain: int, args) -> dict:
    import rclpy
    from rclpy.context import Context
    from rclpy.duration import Duration
    from rov_depth_control import topics
    from rov_depth_control.analysis.losses import grid_losses, LOSSES_KEY
    from rov_depth_control.bag import read_info, read_series
    from rov_depth_control.core.params import load_scenario
    from rov_depth_control.ros.messages import msg_type
    from rov_depth_control.ros.qos import STREAM_QOS
    from rov_depth_control.sil.graph import PUBLISHES

    env = dict(os.environ, ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')
    scenario = load_scenario()
    rates = {t: scenario['plant_rate'] if t in PUBLISHES['plant'] else scenario['control_rate']
             for t in topics.TOPICS}
    depth = [] if args.depth is None else ['-p', f'queue_depth:={args.depth}']
    rec = subprocess.Popen([str(BIN / 'recorder'), '--ros-args', '-p', f'bag_path:={out}',
                            '-p', f'drain_period:={args.drain}', *depth, '-p',
                            'topics:=[' + ','.join(topics.TOPICS) + ']'],
                           env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    ctx = Context()
    rclpy.init(context=ctx, domain_id=domain)
    node = rclpy.create_node('stress_publisher', context=ctx)
    pubs = {t: node.create_publisher(msg_type(t), t, STREAM_QOS) for t in topics.TOPICS}
    busy = [subprocess.Popen([sys.executable, '-c', 'while True: pass'])
            for _ in range(args.busy)]
    joiners = []
    try:
        deadline = time.monotonic() + 30
        while any(p.get_subscription_count() < 1 for p in pubs.values()):
            if time.monotonic() > deadline or rec.poll() is not None:
                raise SystemExit('recorder_stress: the recorder did not subscribe')
            time.sleep(0.05)
        time.sleep(1.0)  # its side of the match
        # Joiners, one every --join-every s, each staying 2 s, through the round.
        joiner_env = {k: v for k, v in env.items()
                      if k not in ('FASTRTPS_DEFAULT_PROFILES_FILE',
                                   'FASTDDS_DEFAULT_PROFILES_FILE')}
        stop_joining = [False]

        def join_loop():
            while not stop_joining[0]:
                joiners.append(subprocess.Popen(
                    [sys.executable, str(JOINER), 'subscriber', str(domain), '2'],
                    env=joiner_env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
                time.sleep(args.join_every)

        import threading
        threading.Thread(target=join_loop, daemon=True).start()
        stall = (args.seconds / 2, args.stall, rec.send_signal) if args.stall else None
        counts = publish(node, pubs, rates, args.seconds, stall)
        stop_joining[0] = True
        acked = all(p.wait_for_all_acked(Duration(seconds=15)) for p in pubs.values())
        time.sleep(1.0)
    finally:
        for b in busy:
            b.kill()
        rec.send_signal(signal.SIGINT)
        log = rec.communicate(timeout=60)[0]
        for j in joiners:
            try:
                j.wait(timeout=20)
            except subprocess.TimeoutExpired:
                j.kill()
        node.destroy_node()
        rclpy.try_shutdown(context=ctx)
    info = read_info(out)
    losses = json.loads(info.custom_data.get(LOSSES_KEY, '{}'))
    series = read_series(out)
    result = {'acked': acked, 'joiners': len(joiners), 'recorder_exit': rec.returncode,
              'topics': {}}
    for t in topics.TOPICS:
        g = grid_losses(series[t].stamp_ns) if t in series else None
        e = losses.get(t, {})
        result['topics'][t] = {'published': counts[t], 'in_bag': info.counts.get(t, 0),
                               'sequence_gaps': e.get('sequence_gaps'),
                               'middleware_lost': e.get('middleware_lost'),
                               'grid_missing': g and g['missing'],
                               'gaps': g and g['gaps']}
    result['lost'] = sum(v['published'] - v['in_bag'] for v in result['topics'].values())
    result['log'] = [ln for ln in log.splitlines() if 'miss' in ln or 'lost' in ln][:5]
    return result


def stop_round(out: Path, domain: int, args) -> dict:
    import rclpy
    from rclpy.context import Context
    from rclpy.duration import Duration
    from rov_depth_control import cdr, topics
    from rov_depth_control.bag import read_info
    from rov_depth_control.ros.messages import msg_type
    from rov_depth_control.ros.qos import STREAM_QOS

    env = dict(os.environ, ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')
    names = list(topics.TOPICS)
    procs = [subprocess.Popen([str(BIN / 'recorder'), '--ros-args', '-p',
                               f'bag_path:={out / f"bag{i}"}', '-p',
                               'topics:=[' + ','.join(names) + ']'],
                              env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
             for i in range(args.recorders)]
    ctx = Context()
    rclpy.init(context=ctx, domain_id=domain)
    node = rclpy.create_node('stress_publisher', context=ctx)
    sent = 0
    try:
        pubs = {t: node.create_publisher(msg_type(t), t, STREAM_QOS) for t in names}
        while any(p.get_subscription_count() < args.recorders for p in pubs.values()):
            time.sleep(0.05)
        time.sleep(1.0)

        def publish(k):
            nonlocal sent
            for _ in range(k):
                for t, pub in pubs.items():
                    pub.publish(cdr.encode(t, 10 ** 12 + sent * 2_000_000, 1.0))
                sent += 1

        publish(200)
        # Acknowledged and taken before the stop: the writer's history (STREAM_QOS, 2000)
        # then holds the whole backlog, so nothing is lost to it.
        time.sleep(0.5)
        for p in procs:
            p.send_signal(signal.SIGSTOP)
        publish(args.backlog)
        for p in procs:
            p.send_signal(signal.SIGCONT)
        acked = all(p.wait_for_all_acked(Duration(seconds=30)) for p in pubs.values())
        for p in procs:
            p.send_signal(signal.SIGINT)
        for p in procs:
            p.communicate(timeout=60)
    finally:
        for p in procs:
            if p.poll() is None:
                p.kill()
        node.destroy_node()
        rclpy.try_shutdown(context=ctx)
    lacks = []
    for i in range(args.recorders):
        counts = read_info(out / f'bag{i}').counts
        lacks.append({t: sent - counts.get(t, 0) for t in names if counts.get(t, 0) != sent})
    return {'acked': acked, 'published_per_topic': sent,
            'exit_codes': [p.returncode for p in procs], 'lacks': lacks,
            'lost': sum(sum(d.values()) for d in lacks)}


def main() -> int:
    import domain_coordinator
    ap = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    ap.add_argument('mode', choices=('load', 'stop'))
    ap.add_argument('--out', type=Path, required=True)
    ap.add_argument('--recorders', type=int, default=3, help='stop: recorders per round')
    ap.add_argument('--backlog', type=int, default=1500,
                    help='stop: samples per topic queued at SIGINT (below the depth of '
                         'the queues and of the writers, 2000)')
    ap.add_argument('--rounds', type=int, default=5)
    ap.add_argument('--seconds', type=float, default=20.0)
    ap.add_argument('--drain', type=float, default=0.05, help="the recorder's drain_period [s]")
    ap.add_argument('--depth', type=int, help="the recorder's queue_depth (default: its own)")
    ap.add_argument('--busy', type=int, default=1, help='busy loops')
    ap.add_argument('--join-every', type=float, default=0.5, help='[s] between joiners')
    ap.add_argument('--stall', type=float, default=0.0,
                    help='[s] SIGSTOP the recorder this long in the middle of each round')
    args = ap.parse_args()
    if args.out.exists():
        print(f'recorder_stress: error: {args.out} exists; choose a new --out', file=sys.stderr)
        return 2
    args.out.mkdir(parents=True)
    rounds = []
    for i in range(args.rounds):
        with domain_coordinator.domain_id() as dom:
            r = (one_round if args.mode == 'load' else stop_round)(
                args.out / f'round{i + 1:02d}', dom, args)
        rounds.append(r)
        if args.mode == 'stop':
            print(f"round {i + 1}: acked {r['acked']}, exit {r['exit_codes']}, "
                  f"lost {r['lost']}: {r['lacks']}", flush=True)
            continue
        worst = {t: v for t, v in r['topics'].items() if v['published'] != v['in_bag']}
        print(f"round {i + 1}: acked {r['acked']}, {r['joiners']} joiners, lost {r['lost']}"
              + (f': {json.dumps(worst)}' if worst else ''), flush=True)
    doc = {'args': {k: str(v) for k, v in vars(args).items()}, 'command': ' '.join(sys.argv),
           'date_utc': datetime.datetime.utcnow().isoformat() + 'Z', 'rounds': rounds}
    (args.out / 'stress.json').write_text(json.dumps(doc, indent=2) + '\n')
    print(f"total lost {sum(r['lost'] for r in rounds)} over {len(rounds)} rounds")
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
