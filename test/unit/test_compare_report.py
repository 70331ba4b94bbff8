"""The compare report: chunks joined by seed, statistics equal to numpy's, the files it writes."""

import json
import math

import numpy as np
from numpy.testing import assert_allclose, assert_array_equal
import pytest

from rov_depth_control.compare import figures, report, summary as cmp
from rov_depth_control.compare.tasks import ChunkResult, METRICS

Z95 = 1.959963984540054
# Statistics computed from the same numbers by another summation order: a few ulps apart.
RTOL = 1e-12


def _trace(seed, n=400):
    t = np.arange(n) * 0.05
    rng = np.random.default_rng(seed)
    z = 1.0 - np.exp(-t) + 0.01 * rng.standard_normal(n)
    d = 2.0 * np.sin(0.5 * t)
    return {'t': t, 'z': z, 'z_d': np.ones(n), 'u': 5.0 * np.exp(-t) + d, 'd': d,
            'd_hat': d + 0.1 * rng.standard_normal(n)}


def _chunks(scenario, controller, values, chunk_seeds, trace_first=True):
    """Split per-seed ``values`` (name -> array indexed by seed) into chunks of those seeds."""
    out = []
    for i, seeds in enumerate(chunk_seeds):
        seeds = np.asarray(seeds, dtype=np.int64)
        keep = trace_first and i == 0
        out.append(ChunkResult(scenario, controller, seeds,
                               {m: np.asarray(v, dtype=float)[seeds] for m, v in values.items()},
                               _trace(int(seeds[0])) if keep else None, 100 * seeds.size, 0.1))
    return out


def _values(rng, n, scale=1.0, offset=0.0):
    """Per-seed values of every metric (positive, like mean squares)."""
    return {m: offset + scale * rng.uniform(1.0, 2.0, n) for m in METRICS}


def _ci(x):
    mean, std = np.mean(x), np.std(x, ddof=1)
    half = Z95 * std / math.sqrt(x.size)
    return mean, std, [mean - half, mean + half]


def _assert_stats(s, x):
    mean, std, ci = _ci(x)
    assert s['n'] == x.size
    assert_allclose(s['mean'], mean, rtol=RTOL, atol=0.0)
    assert_allclose(s['std'], std, rtol=RTOL, atol=0.0)
    assert_allclose(s['ci95'], ci, rtol=RTOL, atol=0.0)


@pytest.fixture
def matrix():
    """Two scenarios x three controllers over seeds 0..29, chunks arriving out of order."""
    rng = np.random.default_rng(11)
    n = 30
    vals = {}
    for s in ('paper', 'waves'):
        base = _values(rng, n)
        vals[(s, 'none')] = base
        vals[(s, 'rbf_gd')] = {m: 0.5 * v + 0.01 * rng.standard_normal(n) for m, v in base.items()}
        vals[(s, 'pid')] = {m: 2.0 * v for m, v in base.items()}
    chunks = []
    for (s, c), v in vals.items():
        order = [range(0, 10), range(10, 20), range(20, 30)]
        chunks += _chunks(s, c, v, order[::-1] if c == 'rbf_gd' else order)
    cells = cmp.assemble(chunks[::-1])
    summary = cmp.compare_summary(cells, ['paper', 'waves'], ['none', 'rbf_gd', 'pid'], 'none')
    return vals, cells, summary


def test_assemble_joins_chunks_in_seed_order_and_keeps_the_trace():
    rng = np.random.default_rng(1)
    values = _values(rng, 12)
    chunks = _chunks('paper', 'pid', values, [[4, 5, 6, 7], [0, 1, 2, 3], [8, 9, 10, 11]])
    cells = cmp.assemble([chunks[2], chunks[0], chunks[1]])
    cell = cells[('paper', 'pid')]
    assert list(cells) == [('paper', 'pid')]
    assert cell.seeds.dtype == np.int64
    assert_array_equal(cell.seeds, np.arange(12))
    for m in METRICS:
        assert_array_equal(cell.metrics[m], values[m])  # a reordering: exact
    assert cell.trace is chunks[0].trace  # the one chunk with a trace, seeds 4..7


def test_assemble_refuses_a_seed_twice():
    values = _values(np.random.default_rng(2), 8)
    chunks = _chunks('waves', 'none', values, [[0, 1, 2, 3], [3, 4, 5]])
    with pytest.raises(ValueError, match=r"\('waves', 'none'\).*seed 3 arrived twice"):
        cmp.assemble(chunks)


def test_assemble_refuses_chunks_with_different_metrics():
    values = _values(np.random.default_rng(3), 4)
    a, b = _chunks('paper', 'none', values, [[0, 1], [2, 3]])
    b = b._replace(metrics={'u_mse': b.metrics['u_mse']})
    with pytest.raises(ValueError, match='different metrics'):
        cmp.assemble([a, b])


def test_summary_statistics_equal_numpy(matrix):
    vals, _, summary = matrix
    for (s, c), v in vals.items():
        for m in METRICS:
            st = summary['stats'][s][c][m]
            _assert_stats(st, v[m])
            assert st['nan_count'] == 0
    assert summary['n_seeds'] == {'paper': 30, 'waves': 30}
    assert summary['metrics']['z_err_mse']['unit'] == 'm^2'


def test_paired_differences_are_the_statistics_of_the_aligned_difference(matrix):
    vals, _, summary = matrix
    for s in ('paper', 'waves'):
        for c in ('rbf_gd', 'pid'):
            for m in METRICS:
                diff = vals[(s, c)][m] - vals[(s, 'none')][m]  # both indexed by seed
                p = summary['paired'][s][c][m]
                _assert_stats(p, diff)
                assert_allclose(p['relative'], np.mean(diff) / np.mean(vals[(s, 'none')][m]),
                                rtol=RTOL, atol=0.0)
                assert p['nan_count'] == 0
    assert 'none' not in summary['paired']['paper']


def test_a_constant_offset_is_significant_and_zero_mean_noise_follows_its_ci():
    rng = np.random.default_rng(5)
    n = 12
    ref = _values(rng, n)
    noise = 1e-3 * rng.standard_normal(n)
    other = {m: v + (0.25 if m == 'u_mse' else noise) for m, v in ref.items()}
    cells = cmp.assemble(_chunks('paper', 'none', ref, [range(n)])
                         + _chunks('paper', 'pid', other, [range(6, n), range(6)]))
    p = cmp.compare_summary(cells, ['paper'], ['none', 'pid'], 'none')['paired']['paper']['pid']
    assert p['u_mse']['significant'] is True
    assert_allclose(p['u_mse']['mean'], 0.25, rtol=RTOL)
    _, _, (lo, hi) = _ci(other['z_err_mse'] - ref['z_err_mse'])
    assert lo < 0.0 < hi  # this seed's noise does leave 0 inside: the other branch is tested
    assert p['z_err_mse']['significant'] == bool(lo > 0.0 or hi < 0.0)
    assert_allclose(p['z_err_mse']['ci95'], [lo, hi], rtol=RTOL, atol=0.0)


def test_cells_report_the_median_the_95th_percentile_and_the_worst_seed(matrix):
    vals, _, summary = matrix
    for (s, c), v in vals.items():
        for m in METRICS:
            x = np.sort(v[m])  # 30 seeds: P50 halfway between the 15th and 16th
            st = summary['stats'][s][c][m]
            assert_allclose(st['p50'], 0.5 * (x[14] + x[15]), rtol=RTOL, atol=0.0)
            # P95 at rank 0.95 (n - 1) = 27.55, linear between ranks 27 and 28.
            assert_allclose(st['p95'], x[27] + 0.55 * (x[28] - x[27]), rtol=RTOL, atol=0.0)
            assert st['worst'] == x[-1]


@pytest.mark.parametrize('offset,threshold,equal', [
    (0.25e-3, cmp.PRACTICAL_THRESHOLD, True),  # 0.25 mm: below a Bar30's 2 mm
    (0.25e-3, 0.1e-3, False),
    (3e-3, cmp.PRACTICAL_THRESHOLD, False),
])
def test_a_difference_below_the_threshold_is_equal_though_its_interval_excludes_zero(
        offset, threshold, equal):
    rng = np.random.default_rng(8)
    n = 40
    ref = _values(rng, n, scale=0.01)
    other = {m: v + offset + 1e-6 * rng.standard_normal(n) for m, v in ref.items()}
    cells = cmp.assemble(_chunks('paper', 'none', ref, [range(n)])
                         + _chunks('paper', 'pid', other, [range(n)]))
    summary = cmp.compare_summary(cells, ['paper'], ['none', 'pid'], 'none', threshold)
    assert summary['threshold'] == threshold
    for m, (unit, _) in METRICS.items():
        p = summary['paired']['paper']['pid'][m]
        assert p['ci95'][0] > 0.0  # the interval excludes zero for every metric
        # The threshold is a depth: only metrics in metres can be equal by it.
        assert p['equal'] is (equal and unit == 'm'), m
        assert p['significant'] is not p['equal'], m


def test_nan_values_are_left_out_and_counted():
    rng = np.random.default_rng(6)
    n = 20
    ref, other = _values(rng, n), _values(rng, n)
    ref['settling_time'][[2, 7]] = np.nan
    other['settling_time'][[7, 11, 15]] = np.nan
    cells = cmp.assemble(_chunks('paper', 'none', ref, [range(10), range(10, n)])
                         + _chunks('paper', 'pid', other, [range(n)]))
    summary = cmp.compare_summary(cells, ['paper'], ['none', 'pid'], 'none')
    st = summary['stats']['paper']['pid']['settling_time']
    assert st['nan_count'] == 3
    _assert_stats(st, other['settling_time'][~np.isnan(other['settling_time'])])
    p = summary['paired']['paper']['pid']['settling_time']
    both = ~np.isnan(ref['settling_time']) & ~np.isnan(other['settling_time'])
    assert p['nan_count'] == 4  # seeds 2, 7, 11, 15
    _assert_stats(p, other['settling_time'][both] - ref['settling_time'][both])


def test_seeds_unlike_the_reference_are_refused():
    rng = np.random.default_rng(7)
    cells = cmp.assemble(_chunks('waves', 'none', _values(rng, 10), [range(10)])
                         + _chunks('waves', 'pid', _values(rng, 10), [range(9)]))
    with pytest.raises(ValueError, match=r"scenario 'waves'.*'pid'.*reference 'none'"):
        cmp.compare_summary(cells, ['waves'], ['none', 'pid'], 'none')
    with pytest.raises(ValueError, match=r"no results for cell.*\('waves', 'rbf_gd'\)"):
        cmp.compare_summary(cells, ['waves'], ['none', 'rbf_gd'], 'none')


def test_ranking_by_mean_tracking_error(matrix):
    _, _, summary = matrix
    for s in ('paper', 'waves'):
        means = {c: summary['stats'][s][c][cmp.RANK_METRIC]['mean']
                 for c in ('none', 'rbf_gd', 'pid')}
        assert summary['ranking'][s] == sorted(means, key=means.get)
        assert summary['best'][s] == min(means, key=means.get) == 'rbf_gd'
        assert summary['worst'][s] == max(means, key=means.get) == 'pid'


def test_markdown_names_every_cell_with_its_value(matrix):
    vals, _, summary = matrix
    md = report.markdown(summary)
    assert md.splitlines()[0].startswith('# ') and '30 seeds' in md.splitlines()[0]
    assert "'none'" in md.splitlines()[0]
    for s in ('paper', 'waves'):
        assert f'| {s} |' in md
    for c in ('none', 'rbf_gd', 'pid'):
        assert c in md
    for m, (unit, _) in METRICS.items():
        assert f'## {m} [{unit}]' in md
    x = vals[('waves', 'pid')]['u_mse']
    mean, _, (lo, hi) = _ci(x)
    assert f'{mean:.3g} [{lo:.3g}, {hi:.3g}]' in md
    p = summary['paired']['paper']['pid']['z_err_mse']
    assert p['significant']  # pid = 2 x none on every seed
    assert f"**{p['mean']:.3g} [" in md
    assert '| paper | rbf_gd < none < pid | rbf_gd | pid |' in md
    st = summary['stats']['waves']['pid']['peak_abs_error']
    assert f"{st['p50']:.3g}/{st['p95']:.3g}/{st['worst']:.3g}" in md


def _png(path):
    data = path.read_bytes()
    return data[:8] == b'\x89PNG\r\n\x1a\n' and len(data) > 10000


def test_write_compare_writes_every_file_and_valid_json(matrix, tmp_path):
    vals, cells, summary = matrix
    # A cell that never settled on any seed: its mean is NaN, null in the JSON.
    cells[('waves', 'pid')].metrics['settling_time'][:] = np.nan
    summary = cmp.compare_summary(cells, ['paper', 'waves'], ['none', 'rbf_gd', 'pid'], 'none')
    meta = {'machine': 'test', 'wall_s': np.float64(1.5), 'workers': np.int64(4)}
    report.write_compare(tmp_path / 'out', cells, summary, {'paper': 40.0}, meta)
    out = tmp_path / 'out'
    doc = json.loads((out / 'compare.json').read_text())
    assert doc['meta'] == {'machine': 'test', 'wall_s': 1.5, 'workers': 4}
    assert doc['stats']['waves']['pid']['settling_time']['mean'] is None
    assert doc['stats']['waves']['pid']['settling_time']['nan_count'] == 30
    assert_allclose(doc['stats']['paper']['none']['u_mse']['mean'],
                    np.mean(vals[('paper', 'none')]['u_mse']), rtol=RTOL)
    assert (out / 'compare.md').read_text() == report.markdown(summary)
    assert report.markdown(doc).splitlines()[0] == report.markdown(summary).splitlines()[0]
    for name in ('compare_heatmap.png', 'scenario_paper.png', 'scenario_waves.png'):
        assert _png(out / name), name


def test_heatmap_is_a_png(matrix, tmp_path):
    _, _, summary = matrix
    figures.plot_heatmap(summary, tmp_path / 'h.png')
    assert _png(tmp_path / 'h.png')


def test_best_worst_without_a_trace_names_the_cell(matrix, tmp_path):
    _, cells, summary = matrix
    cells[('paper', 'pid')] = cells[('paper', 'pid')]._replace(trace=None)
    with pytest.raises(ValueError, match=r"\('paper', 'pid'\) has no trace"):
        figures.plot_best_worst(cells, summary, 'paper', tmp_path / 'p.png', thrust_limit=40.0)
    with pytest.raises(ValueError, match=r"\('paper', 'pid'\) has no trace"):
        report.write_compare(tmp_path / 'out', cells, summary, {}, {})
    assert not (tmp_path / 'out').exists()  # refused before writing anything
    figures.plot_best_worst(cells, summary, 'waves', tmp_path / 'w.png', thrust_limit=math.inf)
    assert _png(tmp_path / 'w.png')


def test_the_answer_is_in_the_json_the_markdown_and_the_figure(matrix, tmp_path):
    _, cells, _ = matrix
    names = ['none', 'rbf_gd', 'pid']
    for s in ('paper', 'waves'):  # the PID beyond the thrust limit on half of the ticks
        for c, sat in (('none', 0.0), ('rbf_gd', 0.0), ('pid', 0.5)):
            cells[(s, c)].metrics['saturated_fraction'][:] = sat
    summary = cmp.compare_summary(cells, ['paper', 'waves'], names, 'none',
                                  thrust_limits={'paper': 1000.0, 'waves': 1000.0})
    for s in ('paper', 'waves'):
        a = summary['answer'][s]
        # The rule by hand: the eligible controller of least mean steady RMS error, ties
        # within the threshold broken by the lower chatter.
        st = summary['stats'][s]
        ok = [c for c in names if st[c]['saturated_fraction']['mean'] <= cmp.SATURATION_BOUND
              and st[c]['thrust_chatter']['mean'] <= cmp.CHATTER_BOUND * 1000.0]
        best = min(st[c]['steady_rms_error']['mean'] for c in ok)
        tied = [c for c in ok
                if st[c]['steady_rms_error']['mean'] <= best + cmp.PRACTICAL_THRESHOLD]
        assert a['fly'] == min(tied, key=lambda c: st[c]['thrust_chatter']['mean'])
        assert a['runner_up'] in names and a['runner_up'] != a['fly']
        assert a['excluded'] == {'pid': 'beyond the thrust limit on 50% of the ticks'}
    # The oracle is never chosen, the thrust limit excludes.
    tight = cmp.compare_summary(cells, ['paper'], names, 'none', thrust_limits={'paper': 1e-3},
                                oracles={'paper': ('rbf_gd',)})
    assert tight['answer']['paper']['fly'] is None
    assert 'oracle' in tight['answer']['paper']['excluded']['rbf_gd']
    md = report.markdown(summary)
    assert md.splitlines()[2] == '## Which controller to fly'
    fly = summary['answer']['paper']['fly']
    assert report.answer_lines(summary)[0].startswith(f'paper: fly {fly} (')
    report.write_compare(tmp_path / 'out', cells, summary, {'paper': 1000.0}, {})
    doc = json.loads((tmp_path / 'out' / 'compare.json').read_text())
    assert doc['answer']['waves']['fly'] == summary['answer']['waves']['fly']
    assert report.shown_controllers(summary, 'paper') == list(dict.fromkeys(
        [summary['answer']['paper']['fly'], 'none']))
