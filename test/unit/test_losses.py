"""Counting lost messages: the stamps' grid and the recorder's counts (analysis.losses)."""

import numpy as np
import pytest

from rov_depth_control.analysis.losses import (grid_losses, loss_phrases, lost, StampTally,
                                               topic_losses)

P = 5_000_000  # [ns]


def realtime_stamps(n, seed, late_share=0.005, late_max=0.02):
    """
    Stamps of a loop on a steady schedule, each stamped when it ran.

    Every tick is a little late (exponential, 0.4 ms), a few by up to ``late_max``
    seconds; the ticks due meanwhile then run at once, in order, as a timer catches up.
    """
    rng = np.random.default_rng(seed)
    late = rng.exponential(0.4e6, n)
    few = rng.random(n) < late_share
    late[few] += rng.uniform(0.6 * P, late_max * 1e9, few.sum())
    out, prev = np.empty(n, np.int64), -1
    for k in range(n):
        out[k] = prev = max(int(k * P + late[k]), prev + 50_000)
    return out


@pytest.mark.parametrize('drop', [[], [1], [4000 - 2], [5, 6, 7], [100, 140], [2500]])
def test_a_grid_names_each_missing_sample_with_its_time(drop):
    stamps = np.delete(np.arange(4000) * 2_000_000 + 7, drop)
    g = grid_losses(stamps, origin_ns=7)
    assert (g['expected'], g['in_bag'], g['missing']) == (4000, 4000 - len(drop),
                                                          len(drop))
    runs = []
    for k in drop:  # consecutive drops are one gap, named by its first sample
        if runs and runs[-1][0] + 2_000_000 * runs[-1][1] == k * 2_000_000:
            runs[-1][1] += 1
        else:
            runs.append([k * 2_000_000, 1])
    assert g['gaps'] == [{'at_s': t / 1e9, 'missing': n} for t, n in runs]
    assert g['period_s'] == 0.002


@pytest.mark.parametrize('seed', range(8))
def test_late_ticks_are_not_losses_and_skipped_ones_are(seed):
    stamps = realtime_stamps(6000, seed)
    assert grid_losses(stamps)['missing'] == 0, grid_losses(stamps)['gaps']
    rng = np.random.default_rng(100 + seed)
    drop = np.sort(rng.choice(np.arange(40, 5960), 4, replace=False))
    g = grid_losses(np.delete(stamps, drop))
    assert g['missing'] == 4, (drop, g['gaps'])


def test_the_online_tally_equals_the_offline_count_and_ignores_repeats():
    stamps = np.delete(realtime_stamps(3000, 11), [500, 501, 2000])
    tally = StampTally()
    for t in stamps.tolist():
        tally.add(t)
        if t == stamps[1000]:
            tally.add(t)  # a repeat: a second publisher, not on the grid
    assert tally.result() == grid_losses(stamps)
    assert tally.result()['missing'] == 3 and tally.repeats == 1


def test_the_recorders_counts_make_a_loss_and_the_grid_alone_does_not():
    counts = {'received': 100, 'written': 98, 'sequence_gaps': 1, 'middleware_lost': 1}
    assert lost(counts) == 3
    stamps = {'/a': np.delete(np.arange(100) * P, [50]), '/b': np.arange(100) * P}
    whole = {'received': 100, 'written': 100, 'sequence_gaps': 0, 'middleware_lost': 0}
    losses = topic_losses(stamps, {'/a': dict(counts), '/b': whole}, origin_ns=0)
    assert [e['lost'] for e in losses.values()] == [3, 0]
    assert loss_phrases(losses) == [
        '/a lost 3 messages (sequence gaps 1, middleware lost 1, 2 received and not written) '
        'and misses 1 grid sample at t = 0.250 s']
    # A grid sample missing, nothing lost: a skipped tick, not a loss.
    skipped = topic_losses({'/b': stamps['/a']}, {'/b': {'received': 99, 'written': 99}})
    assert loss_phrases(skipped, grid=False) == []
    assert loss_phrases(skipped) == ['/b misses 1 grid sample at t = 0.250 s']


def test_a_sil_case_with_a_message_lost_is_not_ok(tmp_path):
    # What sil/run.py makes a case's status of: the recorder's counts in the bag.
    import json

    from rov_depth_control import cdr, topics
    from rov_depth_control.analysis.losses import LOSSES_KEY
    from rov_depth_control.bag import BagWriter, read_info, read_series
    from rov_depth_control.sil.run import case_losses

    bag = BagWriter(tmp_path / 'bag', flush_interval=None)
    bag.add_topic(topics.DEPTH, topics.TOPICS[topics.DEPTH][0])
    for k in [*range(50), *range(51, 100)]:  # sample 50 never reached the recorder
        bag.write(topics.DEPTH, cdr.encode(topics.DEPTH, k * 2_000_000, 0.0), k)
    counts = {'received': 99, 'written': 99, 'sequence_gaps': 1, 'middleware_lost': 0}
    bag.set_custom_data(LOSSES_KEY, json.dumps({topics.DEPTH: counts}))
    bag.close()
    losses = case_losses(read_series(tmp_path / 'bag'), read_info(tmp_path / 'bag').custom_data,
                         0, 100 * 2_000_000)
    assert loss_phrases(losses, grid=False) == [
        f'{topics.DEPTH} lost 1 message (sequence gaps 1)']
    assert losses[topics.DEPTH]['grid']['gaps'] == [{'at_s': 0.1, 'missing': 1}]
