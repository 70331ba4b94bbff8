"""
The whole run.

Every case in turn (:func:`run_sil`), then the counts of every bag and Table 1 / Figure 3 from
them (:func:`finish`).
"""

from __future__ import annotations

import contextlib
import json
import os
from pathlib import Path
from typing import Any, Callable, Dict, List, Mapping, Optional

from .bags import bag_sequences, recorder_report, trim
from .case import CaseRun
from .checks import (deadline_check, deadline_summary, grid_check, lockstep_shortfall,
                     realtime_warnings, sequence_check, stop_warnings, timing_warnings)
from .config import SilConfig, write_params_file
from .dds import use_fastdds_profile
from .errors import SilError
from .probe import RUN_KEEP, TopicWatch
from .progress import Progress
from .. import deadlines, topics
from ..analysis.losses import loss_phrases, recorder_losses, topic_losses


def _write_json(path: Path, doc: Mapping[str, Any]) -> str:
    """
    Write ``doc`` atomically; return why it could not be ('' when written).

    A write that fails (a full disk) leaves no temporary file behind.
    """
    tmp = path.with_suffix('.json.tmp')
    try:
        tmp.write_text(json.dumps(doc, indent=2, default=str) + '\n')
        os.replace(tmp, path)
    except OSError as exc:
        with contextlib.suppress(OSError):
            tmp.unlink(missing_ok=True)
        return f'{path.name} not written: {exc.strerror or exc}'
    return ''


def _disk_full(cfg: SilConfig, case: str, rec_line: str) -> str:
    """Say that the recorder stopped for lack of space, and what its (finalized) bag holds."""
    from ..bag import BagError, read_info, read_series, STOPPED_KEY
    from ..commands.analyze_bags import coverage

    bag = cfg.out / case
    reason = rec_line.split('[recorder]: ', 1)[-1].split('; the bag is finalized')[0]
    filled_up = False
    try:  # the bag says why: the recorder's log may be on the disk that filled up
        stopped = json.loads(read_info(bag).custom_data.get(STOPPED_KEY) or 'null')
        if isinstance(stopped, dict) and stopped.get('reason'):
            reason, filled_up = str(stopped['reason']), bool(stopped.get('filled_up'))
    except (BagError, OSError, ValueError):
        pass
    try:
        cov = coverage(read_series(bag), cfg.scenario['duration'])
        held = (f"{bag} holds {cov['covered_s']:.1f} of the run's "
                f"{cfg.scenario['duration']:g} s, finalized: `rov-depth analyze {bag}` reads it")
    except (BagError, OSError) as exc:
        held = f'its bag {bag} is unreadable: {exc}'
    state = 'full' if filled_up else 'nearly full'
    return f"case '{case}' stopped: the recorder's disk is {state} ({reason}); {held}"


def _new_run_doc(cfg: SilConfig) -> Dict[str, Any]:
    """Return the run's record (sil_run.json) before its first case."""
    return {
        'status': 'running', 'lockstep': cfg.lockstep, 'duration': cfg.scenario['duration'],
        'estimators': cfg.cases, 'params_file': str(cfg.params_file),
        'source_params_file': str(cfg.source_params_file) if cfg.source_params_file else None,
        'executables': {n: str(p) for n, p in cfg.executables.items()},
        'fastdds_profile': use_fastdds_profile(cfg.out / 'logs'), 'cases': {}}


def _run_case(cfg: SilConfig, case: str, run_doc: Dict[str, Any],
              observed: Dict[str, Dict[str, TopicWatch]], progress: Progress,
              domain_id_source: Callable) -> None:
    """One case on a domain held for it; its record is written even if it fails."""
    run_json = cfg.out / 'sil_run.json'
    with domain_id_source() as dom:
        progress.line(f'sil {case}: starting on ROS_DOMAIN_ID {dom}')
        cr = CaseRun(cfg, case, dom, progress, probe_keep=RUN_KEEP)
        run_doc['cases'][case] = cr.record = {'domain_id': dom, 'status': 'running'}
        try:
            rec = cr.run()
        except SilError:
            from ..bag import FULL_EXIT_CODE
            recorder = cr.sup.children.get('recorder')
            if recorder is None or recorder.poll() != FULL_EXIT_CODE:
                raise
            text = _disk_full(cfg, case, recorder.last_line())
            cr.record['error'] = text
            raise SilError(text) from None
        finally:
            run_doc['cases'][case] = cr.record
            observed[case] = cr.observed
            _write_json(run_json, run_doc)  # run_sil says if it cannot be written
    for line in stop_warnings(case, cr.sup):
        progress.line(line)
    speed = rec.get('loop_speed_vs_real_time')
    progress.line(f"sil {case}: done in {rec['wall_time_s']:.1f} s"
                  + (f' (loop {speed:g}x real time)' if speed else ''))


def _report_deadlines(cfg: SilConfig, run_doc: Dict[str, Any], progress: Progress) -> None:
    """Real time: the rate warnings, and a deadline line per case on stderr and in table1.md."""
    run_doc.setdefault('warnings', []).extend(realtime_warnings(cfg, run_doc))
    summary = deadline_summary(run_doc)
    world = world_lines(run_doc)
    for line in summary + world:
        progress.line(line)
    with open(cfg.out / 'table1.md', 'a') as md:
        md.write('\nDeadlines (budget '
                 f'{deadlines.BUDGET_S * 1e3:g} ms; the largest stamp gap of any '
                 'analysed stream in the window, the latest tick of any loop):\n\n'
                 + ''.join(f'- {line}\n' for line in summary)
                 + '\nThe world (the plant holds the vehicle at its initial state until the '
                 "reference's t = 0):\n\n" + ''.join(f'- {line}\n' for line in world))


def _report_status(run_doc: Dict[str, Any], progress: Progress) -> None:
    """Every warning on stderr; the run is degraded if any case is."""
    degraded = {c: r['status'] for c, r in run_doc['cases'].items()
                if r.get('status', 'ok') != 'ok'}
    for case, text in degraded.items():
        run_doc.setdefault('warnings', []).append(f'sil {case}: {text}')
    for line in run_doc.get('warnings', []):
        progress.line(line)
    run_doc['status'] = 'degraded' if degraded else 'ok'


def run_sil(cfg: SilConfig, progress: Optional[Progress] = None,
            domain_id_source: Optional[Callable] = None) -> Dict[str, Any]:
    """
    All cases, sequentially, then Table 1 / Figure 3 from the bags.

    Writes ``DIR/sil_run.json`` after every case (a failed run leaves its record)
    and ``DIR/table1.json``, ``table1.md``, ``figure3.png``. Returns the table.
    """
    import domain_coordinator

    progress = progress or Progress()
    domain_id_source = domain_id_source or domain_coordinator.domain_id
    write_params_file(cfg.params_file, cfg.scenario, cfg.node_values)
    run_doc = _new_run_doc(cfg)
    if not cfg.lockstep:
        run_doc['warnings'] = [f'sil: {line}' for line in timing_warnings(cfg.scenario)]
        for line in run_doc['warnings']:
            progress.line(line)
    if cfg.live:  # each case's live node serves on the same address
        from ..live import CONNECT_LINE
        progress.line('sil: ' + CONNECT_LINE.format(host=cfg.live[0], port=cfg.live[1]))
    observed: Dict[str, Dict[str, TopicWatch]] = {}
    try:
        for case in cfg.cases:
            _run_case(cfg, case, run_doc, observed, progress, domain_id_source)
        table = finish(cfg, run_doc, observed)
        if not cfg.lockstep:
            _report_deadlines(cfg, run_doc, progress)
        _report_status(run_doc, progress)
    except BaseException as exc:
        run_doc['status'] = 'interrupted' if isinstance(exc, KeyboardInterrupt) else 'failed'
        run_doc['error'] = str(exc) or type(exc).__name__
        problem = _write_json(cfg.out / 'sil_run.json', run_doc)
        if problem and isinstance(exc, SilError):  # one line: what failed and what is not there
            raise type(exc)(f'{exc}; {problem}') from None
        raise
    problem = _write_json(cfg.out / 'sil_run.json', run_doc)
    if problem:
        raise SilError(problem)
    return table


def _message_counts(cfg: SilConfig, full: Mapping[str, Any], window: Mapping[str, Any],
                    bag_counts: Mapping[str, int], seqs: Mapping[str, List[int]],
                    reported: Mapping[str, Any], watches: Mapping[str, TopicWatch]
                    ) -> Dict[str, Dict[str, Any]]:
    """
    Count the messages of each analysed topic.

    Per analysed topic: the publisher's count, the bag's, its sequence numbers, the window's count
    and rate (and, in lockstep, its grid).
    """
    periods = {topics.DEPTH: cfg.t_p, topics.THRUST: cfg.t_c,
               topics.DISTURBANCE_ESTIMATE: cfg.t_c, topics.REF_DEPTH: cfg.t_c}
    counts = {}
    for topic, period in periods.items():
        watch = watches.get(topic)
        entry: Dict[str, Any] = {
            'bag': bag_counts.get(topic, 0),
            'published': watch.seqs[-1] if watch is not None and watch.seqs else None,
            **sequence_check(seqs.get(topic, [])),
            'recorder_reported_gaps': reported['sequence_gaps'].get(topic),
            'window': int(len(window[topic].stamp_ns)) if topic in window else 0}
        entry['rate_hz'] = round(entry['window'] / cfg.scenario['duration'], 1)
        if cfg.lockstep and topic in full:
            entry['grid'] = grid_check(full[topic].stamp_ns, period)
        counts[topic] = entry
    return counts


def _bag_warnings(cfg: SilConfig, case: str, counts: Mapping[str, Mapping[str, Any]],
                  missed: Optional[int]) -> List[str]:
    """Return what the bag lacks: the first messages of a topic, or what the recorder missed."""
    out = []
    late = {t: e['first_seq'] - 1 for t, e in counts.items() if (e['first_seq'] or 1) > 1
            and (cfg.lockstep or t == topics.REF_DEPTH)}
    if late:
        out.append(f'sil {case}: warning: the bag lacks the first messages of the experiment ('
                   + ', '.join(f'{n} of {t}' for t, n in late.items())
                   + '): the recorder matched their publisher after it had published them; '
                   'Table 1 uses what the bag holds')
    if missed:
        out.append(f'sil {case}: warning: the recorder missed {missed} messages '
                   '(overloaded machine? see its log)')
    return out


def _finish_case(cfg: SilConfig, case: str, run_doc: Dict[str, Any],
                 watches: Mapping[str, TopicWatch]) -> Dict[str, Any]:
    """
    Read one case's bag into its record in ``run_doc``.

    Returns the series of its experiment's window.
    """
    from ..bag import BagError, read_info, read_series
    from ..bag.reader import read_statuses
    from ..analysis.world import world_start

    bag = cfg.out / case
    try:
        graph = read_series(bag, topics.GRAPH_TOPICS)
        full = {t: s for t, s in graph.items() if t in topics.TOPICS}
        info = read_info(bag)
        seqs = bag_sequences(bag)
        reported = recorder_report(info.custom_data)
        plant_statuses = read_statuses(bag, topics.PLANT_STATUS)
    except (BagError, OSError, ValueError) as exc:
        raise SilError(f"bag of case '{case}' ({bag}) unreadable: {exc}") from None
    ref = full.get(topics.REF_DEPTH)
    if ref is None or len(ref.stamp_ns) == 0:
        raise SilError(f"bag of case '{case}' ({bag}) holds no {topics.REF_DEPTH} sample")
    start = int(ref.stamp_ns[0])
    window = trim(full, start, start + cfg.n_ticks * cfg.t_c)
    counts = _message_counts(cfg, full, window, info.counts, seqs, reported, watches)
    rec = run_doc['cases'][case]
    rec['message_counts'] = counts
    rec['recorder_missed'] = reported['missed']
    if cfg.lockstep:
        short = lockstep_shortfall(cfg, info.counts)
        if short:
            raise SilError(f"lockstep bag of case '{case}' ({bag}) is incomplete: "
                           + ', '.join(short) + ': its Table 1 would not be the '
                           'in-process one (recorder log: '
                           f"{cfg.out / 'logs' / case / 'recorder.log'})")
    warnings = _bag_warnings(cfg, case, counts, reported['missed'])
    if warnings:
        run_doc.setdefault('warnings', []).extend(warnings)
    rec['window_start_ns'] = start
    rec['world_start'] = world = world_start(plant_statuses, start)
    rec['losses'] = case_losses(graph, info.custom_data, start, start + cfg.n_ticks * cfg.t_c)
    # Not ok: a message a publisher sent is not in the bag. A grid sample missing
    # without a loss is a skipped tick (recorded; the deadline budget judges its gap).
    lost = loss_phrases(rec['losses'], grid=False)
    if lost and cfg.lockstep:
        run_doc.setdefault('warnings', []).append(f"sil {case}: warning: {'; '.join(lost)}")
    if not cfg.lockstep:
        rec['deadlines'] = deadline_check(cfg, case, full, start)
        late = lost + list(rec['deadlines']['late'])
        if world['offset_s'] != 0:  # the world and the reference must share t = 0
            late.append('the world did not start with the reference' if world['t0_ns'] is None
                        else f"the world started {world['offset_s'] * 1e3:+.1f} ms from the "
                             'first reference sample')
        rec['status'] = 'degraded: ' + '; '.join(late) if late else 'ok'
    return window


def case_losses(series: Mapping[str, Any], custom_data: Mapping[str, str], start_ns: int,
                end_ns: int) -> Dict[str, Dict[str, Any]]:
    """
    Return per topic the losses of a case (:func:`.losses.topic_losses` of the analysis).

    The grid is counted inside the experiment's window [start, end) (before t = 0 the
    plant's grid may change phase, and the trajectory runs on until stopped); the
    recorder's counts are over the whole bag.
    """
    import numpy as np

    stamps = {}
    for topic, s in series.items():
        st = np.asarray(s.stamp_ns)
        stamps[topic] = st[(st >= start_ns) & (st < end_ns)]
    return topic_losses(stamps, recorder_losses(custom_data), origin_ns=start_ns)


def world_lines(run_doc: Mapping[str, Any]) -> List[str]:
    """One line per case: the world's t = 0 and how long the plant held the vehicle."""
    from ..analysis.world import world_text
    return [f"sil {case}: world {world_text(rec['world_start'])}"
            for case, rec in run_doc['cases'].items() if rec.get('world_start')]


def finish(cfg: SilConfig, run_doc: Dict[str, Any],
           observed: Optional[Mapping[str, Mapping[str, TopicWatch]]] = None) -> Dict[str, Any]:
    """
    Read every bag, add the counts to ``run_doc``, write Table 1 and Figure 3.

    Table 1 is computed over the experiment's window: ``duration`` seconds from
    the first reference sample of the bag (the real-time trajectory runs on
    until it is stopped). Per topic, ``published`` is the publisher's own count
    (the last ``publication_sequence_number`` the probe received), ``bag`` the
    bag's, with the sequence numbers the recorder stored.
    """
    from ..analysis.report import write_report

    windows = {case: _finish_case(cfg, case, run_doc, (observed or {}).get(case, {}))
               for case in cfg.cases}
    status = {c: run_doc['cases'][c].get('status', 'ok') for c in cfg.cases}
    return write_report(cfg.out, windows, dict(cfg.scenario, estimator=None), source='sil',
                        extra={'case_status': status} if not cfg.lockstep else None)
