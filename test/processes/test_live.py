"""
``rov-depth sil --live``: a Foxglove WebSocket client watches the graph as the Foxglove app does.

The client subscribes to every advertised channel; what it receives on /rov/depth
and /rov/thrust decodes to samples of the run's bag, the status to one the bag
holds. The run is the command itself, one short case, on its private domain with
localhost discovery as every ``rov-depth sil`` run.
"""

from pathlib import Path
import socket
import subprocess
import sys
import threading

from rov_depth_control import cdr, live, topics
from rov_depth_control.bag import read_series
from rov_depth_control.bag.definitions import message_definition
from rov_depth_control.live.client import LiveClient
from rov_depth_control.sil.processes import find_run_processes

ROV_DEPTH = Path(sys.executable).parent / 'rov-depth'


def free_port():
    with socket.socket() as s:
        s.bind(('127.0.0.1', 0))
        return s.getsockname()[1]


def test_a_client_of_live_receives_the_bags_samples(tmp_path):
    out, port = tmp_path / 'out', free_port()
    proc = subprocess.Popen([str(ROV_DEPTH), 'sil', '--out', str(out), '--estimators', 'none',
                             '--duration', '3', '--accept-degraded',
                             '--live', f'127.0.0.1:{port}'],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    client = LiveClient(f'ws://127.0.0.1:{port}')
    errors = []

    def watch():
        try:
            client.connect(timeout=120)
            client.receive()  # until the case's live node stops
        except Exception as exc:  # noqa: B902 (the test's thread reports any)
            errors.append(exc)
        finally:
            client.close()

    watcher = threading.Thread(target=watch, daemon=True)
    watcher.start()
    try:
        stdout, stderr = proc.communicate(timeout=240)
    finally:
        proc.kill()
    watcher.join(30)
    assert proc.returncode == 0, stderr[-2000:]
    assert not errors and not watcher.is_alive(), errors
    where = [line for line in stderr.splitlines() if f'ws://127.0.0.1:{port}' in line]
    assert len(where) == 1 and 'Foxglove' in where[0], stderr

    # Every topic of the bag is advertised as foxglove_bridge does: cdr, the ros2msg schema.
    advertised = {ch['topic']: ch for ch in client.channels.values()}
    assert set(advertised) == set(topics.RECORDED_TOPICS)
    for topic, ch in advertised.items():
        assert ch['encoding'] == live.MESSAGE_ENCODING
        assert ch['schemaName'] == topics.RECORDED_TOPICS[topic]
        assert (ch['schemaEncoding'], ch['schema']) == message_definition(ch['schemaName'])

    series = read_series(out / 'none')
    for topic in (topics.DEPTH, topics.THRUST):
        received = [cdr.decode(data) for _, data in client.messages.get(topic, [])]
        s = series[topic]
        in_bag = dict(zip(s.stamp_ns.tolist(), s.value.tolist()))
        first, last = s.stamp_ns[0], s.stamp_ns[-1]
        # What the recorder was there for: the held vehicle's first samples may reach
        # the live node before the recorder's side of the match is up.
        received = [(stamp, value) for stamp, value in received if first <= stamp <= last]
        # Best effort, and the live node yields the CPU to the loops (niceness 19): on a busy
        # machine it may drop some; the run still shows.
        assert len(received) > 0.1 * len(in_bag), (topic, len(received), len(in_bag))
        wrong = [(st, v, in_bag.get(st)) for st, v in received if in_bag.get(st) != v]
        assert not wrong, (topic, len(wrong), wrong[:5])
        stamps = [stamp for stamp, _ in received]
        assert stamps == sorted(stamps) and len(set(stamps)) == len(stamps), topic
    # The latched status reached a client that subscribed after it was published.
    statuses = [cdr.decode_string(data)
                for _, data in client.messages.get(topics.CONTROLLER_STATUS, [])]
    assert topics.STATUS_OK in statuses, statuses
    assert find_run_processes(str(out)) == []
    layout_paths_resolve(out / 'none')


def layout_paths_resolve(bag):
    """Every curve of the shipped layout reads a value from this bag, decoded by its schema."""
    import json
    import math

    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    from rov_depth_control.live.layout import ERROR_TOPIC, field_value, panels

    series = [s for p in panels(json.loads(live.LAYOUT_PATH.read_text())) for s in p['series']
              if s.topic != ERROR_TOPIC]
    first = {}
    for path in Path(bag).glob('*.mcap'):
        with open(path, 'rb') as f:
            reader = make_reader(f, decoder_factories=[DecoderFactory()])
            for _, channel, _, msg in reader.iter_decoded_messages(
                    topics=list({s.topic for s in series})):
                first.setdefault(channel.topic, msg)
    for s in series:
        value = field_value(first[s.topic], s.field)
        assert isinstance(value, str) or math.isfinite(value), s


def test_a_taken_port_is_refused_before_anything_starts(tmp_path):
    out = tmp_path / 'out'
    with socket.socket() as s:
        s.bind(('127.0.0.1', 0))
        s.listen()
        port = s.getsockname()[1]
        proc = subprocess.run([str(ROV_DEPTH), 'sil', '--out', str(out), '--live',
                               f'127.0.0.1:{port}'], capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith('rov-depth sil: error: --live: '), lines
    assert not out.exists()
