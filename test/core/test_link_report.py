"""The link report: delay_node's events in a bag against the configured link."""

import json
import sys

import cli_run
import numpy as np
import pytest

from tissue_sim_ros.core.io.bag_write import BagWriter
from tissue_sim_ros.core.runtime.latency import LatencyConfig, LatencyError, LatencyProcess
from tissue_sim_ros.core.runtime.link_stats import link_stats

TOPIC = '/delay_node/events'


def events_of(cfg, n, spacing_s=1e-3):
    proc = LatencyProcess(cfg)
    rows = []
    for i in range(n):
        d = proc.on_message(i * spacing_s)
        rows.append((d.seq, i * spacing_s, d.delay_s, float(d.dropped), float(d.duplicated), 0.0))
    return np.array(rows)


def write_events_bag(path, rows):
    w = BagWriter(path)
    w.add_topic(TOPIC, 'std_msgs/msg/Float64MultiArray')
    for r in rows:
        w.write(TOPIC, int(r[1] * 1e9) + 1,
                {'layout': {'dim': [], 'data_offset': 0}, 'data': [float(x) for x in r]})
    w.close()


def test_stats_of_hand_made_events_are_the_counted_ones():
    """Loss runs 2 and 1, one message released before an earlier one, a duplicate."""
    rows = np.array([
        # seq, arrival, delay, dropped, duplicated, overflow
        (0, 0.00, 0.10, 0, 0, 0),
        (1, 0.01, np.nan, 1, 0, 0),
        (2, 0.02, np.nan, 1, 0, 0),
        (3, 0.03, 0.05, 0, 1, 0),  # leaves at 0.08, before message 0 (0.10): a violation
        (4, 0.04, 0.10, 0, 0, 0),
        (5, 0.05, np.nan, 1, 0, 1),
        (6, 0.06, 0.10, 0, 0, 0),
    ])
    s = link_stats(rows, lags_s=[0.01])
    assert (s.messages, s.dropped, s.duplicated, s.overflow) == (7, 3, 1, 1)
    assert s.loss_runs == (2, 1) and s.mean_loss_run == 1.5
    assert s.order_violations == 1
    assert s.mean_ms == pytest.approx(1e3 * np.mean([0.10, 0.05, 0.10, 0.10]))
    with pytest.raises(LatencyError, match='expected rows of 6 values'):
        link_stats(np.zeros((3, 4)))


def run_cli(*args, cwd):
    return cli_run.run([sys.executable, '-m', 'tissue_sim_ros.cli', 'link-report', *args],
                       capture_output=True, text=True, cwd=cwd, timeout=300)


def test_link_report_of_a_preset_shows_delivered_beside_configured(tmp_path):
    """A bag of the intercontinental preset's events at 1 kHz, 20 s.

    The report's delivered figures are the rows' own (computed here with numpy), the
    configured run of the core agrees with them (mean within 5 %: 20 s hold ~100 independent
    delays of this heavy tail, a mean's standard error ~2 ms; loss within a third), the
    rank autocorrelation crosses 1/e near the preset's 0.1 s, and there are no order
    violations; a PNG and a JSON are written.
    """
    from tissue_sim_ros.nodes.delay_node import preset_values

    cfg = LatencyConfig.from_mapping(preset_values('intercontinental'))
    rows = events_of(cfg, 20000)
    write_events_bag(tmp_path / 'bag', rows)
    r = run_cli(str(tmp_path / 'bag'), '--preset', 'intercontinental', '--out', 'rep',
                cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    assert 'configured:' in r.stdout and '0 order violations' in r.stdout
    doc = json.loads((tmp_path / 'rep' / 'link_report.json').read_text())
    got, want = doc['delivered'], doc['configured']
    kept = rows[rows[:, 3] < 0.5, 2] * 1e3
    assert got['mean_ms'] == pytest.approx(kept.mean()) and got['sd_ms'] == pytest.approx(
        kept.std())
    assert got['loss'] == pytest.approx(np.mean(rows[:, 3]))
    assert got['order_violations'] == 0
    assert want['mean_ms'] == pytest.approx(got['mean_ms'], rel=0.05)
    assert want['loss'] == pytest.approx(got['loss'], rel=0.34)
    lags, acf = np.array(got['lags_s']), np.array(got['rank_acf'])
    crossing = lags[np.argmax(acf < np.exp(-1))]
    assert 0.06 < crossing < 0.2, crossing
    assert (tmp_path / 'rep' / 'link_report.png').stat().st_size > 10_000


def test_link_report_counts_the_overtakes_of_a_netem_like_link(tmp_path):
    cfg = LatencyConfig(delay_s=0.05, jitter_s=0.01, jitter_distribution='uniform',
                        jitter_model='per_message', preserve_order=False, seed=2)
    write_events_bag(tmp_path / 'bag', events_of(cfg, 3000))
    r = run_cli(str(tmp_path / 'bag'), '--out', 'rep', cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    doc = json.loads((tmp_path / 'rep' / 'link_report.json').read_text())
    assert doc['configured'] is None
    assert doc['delivered']['order_violations'] > 100


@pytest.mark.parametrize('args,needle', [
    (['--preset', 'moon'], "link preset 'moon'; expected one of intercontinental, lan, space"),
    (['--topic', '/nope'], "no topic '/nope'"),
])
def test_link_report_bad_input_says_what_and_where(tmp_path, args, needle):
    write_events_bag(tmp_path / 'bag', events_of(LatencyConfig(delay_s=0.01), 50))
    r = run_cli(str(tmp_path / 'bag'), *args, '--out', 'rep', cwd=tmp_path)
    assert r.returncode != 0 and needle in r.stderr, r.stderr


def test_the_measured_correlation_time_is_the_configured_one():
    """The first lag of rank autocorrelation below 1/e, from the events alone, is tau.

    Within 25 % (the lag grid's step), normal jitter (uncapped), 60 s at 200 Hz.
    """
    for tau in (0.02, 0.1):
        cfg = LatencyConfig(delay_s=0.1, jitter_s=0.005, jitter_distribution='normal',
                            jitter_correlation_s=tau, seed=3)
        s = link_stats(events_of(cfg, 12000, spacing_s=5e-3))
        assert s.correlation_s == pytest.approx(tau, rel=0.25), tau


def test_a_short_run_of_the_configured_link_agrees_and_the_per_message_link_does_not():
    """Agreement is judged against what runs this long show, and can fail.

    2.9 s at 1 kHz (the demo's live loop). Ten runs of the intercontinental preset with
    seeds of their own mostly fall inside the 95 % spreads of all three figures (mean, sd,
    p99), though a run this short often misses the long-run tolerance of 2 %. A link of
    150 ms with 20 ms normal jitter drawn per message with the order kept (the running
    maximum this project's first link delivered) is judged DIFFERS against the same link in
    time. The preset's own heavy tail drains slowly (a jump to +600 ms takes 2.4 s at the
    fall cap), so runs this short of it span 143-228 ms and could not tell the two apart.
    """
    from dataclasses import replace

    from tissue_sim_ros.core.io.link_report import link_config
    from tissue_sim_ros.core.runtime.link_stats import agreement, configured_reference

    lags = np.geomspace(2e-3, 0.29, 25)
    cfg = link_config('intercontinental')
    ref = configured_reference(cfg, 1e-3, 2.9, lags, window_s=2.9)
    assert ref.window_ranges['windows'] >= 80
    verdicts = [agreement(link_stats(events_of(replace(cfg, seed=100 + k), 2900)), ref)
                for k in range(10)]
    assert sum(v['agrees'] for v in verdicts) >= 7, verdicts
    assert not all(v['mean_ms']['within_tolerance'] for v in verdicts)  # 2.9 s is short
    normal = LatencyConfig(delay_s=0.15, jitter_s=0.02, jitter_distribution='normal',
                           jitter_correlation_s=0.1)
    normal_ref = configured_reference(normal, 1e-3, 2.9, lags, window_s=2.9)
    per_message = replace(normal, jitter_model='per_message', jitter_correlation=0.5, seed=7)
    bad = agreement(link_stats(events_of(per_message, 2900)), normal_ref)
    assert not bad['agrees'] and not bad['mean_ms']['agrees'], bad
    good = agreement(link_stats(events_of(replace(normal, seed=8), 2900)), normal_ref)
    assert good['agrees'], good


def test_a_long_run_still_gets_the_spread_of_runs_as_long_from_its_reference(monkeypatch):
    # the reference run is capped in messages; a measured run so long that the cap held
    # fewer than the 80 quarter-window starts a range needs got "no measured spread" (the
    # demo's link in a loaded CI: 22 s at 1 kHz, 69 starts, half its judged lines missing).
    # The cap now never holds fewer; shown here with a small cap at 10 ms spacing
    from tissue_sim_ros.core.runtime import link_stats as L

    monkeypatch.setattr(L, 'REFERENCE_MAX_MESSAGES', 2_000)
    config = LatencyConfig(delay_s=0.05, jitter_s=0.005, jitter_correlation_s=0.01, seed=3)
    ref = L.configured_reference(config, 0.01, 5.0, None, window_s=5.0)  # 22 x 500 messages
    assert ref.window_ranges['windows'] >= 80
    assert all(len(ref.window_ranges[k]) == 2 for k in L.JUDGED)
    lines = L.agreement_lines(L.agreement(ref, ref), 5.0)
    assert sum(' s show ' in ln for ln in lines) == len(L.JUDGED)
