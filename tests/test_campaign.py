"""sim campaign: campaign files, overlays (sim run --set), runs on Dask (local and a separately started cluster),
resume, determinism across worker counts, reproducibility of each row alone, the summary and the HTML report."""

from __future__ import annotations

import json
import os
import shlex
import shutil
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import yaml

from bag_tools.batch import read_results
from conftest import free_port
from proc_control.cli_support import run_cli
from sim.__main__ import COMMANDS
from sim.campaign import METRIC_COLUMNS, CampaignError, parse_campaign
from sim.scenario import ScenarioError, load_scenario, parse_set_options, unflatten_dotted

ROOT = Path(__file__).resolve().parents[1]
TINY = {
    'name': 'tiny',
    'description': 'two scenarios, two plants, two seeds, 3 s each',
    'scenarios': ['station_keeping', 'simulation1'],
    'seeds': [1, 2],
    'set': {'duration': 3.0},
    'variants': {'list': [{'name': 'still', 'set': {}}, {'name': 'current', 'set': {'current': [0.05, 0.02, 0.0]}}]},
    'acceptance': {'final_position_error_m': {'p95': 0.05}, 'max_thrust_violation_n': {'max': 0.0}},
    'worst': {'by': 'rms_position_error_m', 'count': 2},
}


def sim(*args: str) -> int:
    return run_cli('sim', 'test', COMMANDS, list(args))


def write_campaign(path: Path, data: dict) -> Path:
    path.write_text(yaml.safe_dump(data), encoding='utf-8')
    return path


def metrics_by_run(out: Path) -> dict[str, dict]:
    return {r['run_id']: {k: r[k] for k in METRIC_COLUMNS} for r in read_results(out / 'results.csv')}


# -- campaign files -----------------------------------------------------------------------------------------
def test_random_variants_are_seeded_bounded_rounded_and_do_not_depend_on_the_count():
    spec = {
        'scenarios': ['station_keeping'],
        'variants': {'random': {'count': 20, 'seed': 7, 'nominal': True, 'parameters': {
            'current': {'uniform': [[-0.1, -0.1, 0.0], [0.1, 0.1, 0.0]]},
            'noise.enabled': {'choice': [True, False]},
            'duration': {'normal': [10.0, 3.0], 'clip': [5.0, 12.0]},
        }}},
    }  # fmt: skip
    a = parse_campaign(spec)
    assert len(a.variants) == 21 and a.variants[0].name == 'nominal' and a.variants[0].overlay == {}
    assert a.parameters == ('current', 'noise.enabled', 'duration')
    currents = np.array([v.overlay['current'] for v in a.variants[1:]])
    assert np.all(np.abs(currents[:, :2]) <= 0.1) and np.all(currents[:, 2] == 0.0)
    assert len({tuple(c) for c in currents}) == 20  # really drawn
    durations = [v.overlay['duration'] for v in a.variants[1:]]
    assert min(durations) >= 5.0 and max(durations) <= 12.0
    assert all(float(f'{d:.6g}') == d for d in durations)
    assert {v.overlay['noise.enabled'] for v in a.variants[1:]} == {True, False}
    again = parse_campaign(spec)
    assert [v.overlay for v in again.variants] == [v.overlay for v in a.variants]
    spec['variants']['random']['count'] = 5
    fewer = parse_campaign(spec)
    assert [v.overlay for v in fewer.variants] == [v.overlay for v in a.variants[:6]]


def test_grid_is_the_cartesian_product_and_seeds_expand():
    c = parse_campaign({
        'scenarios': ['station_keeping'], 'seeds': {'count': 3, 'start': 4},
        'variants': {'grid': {'current': [[0, 0, 0], [0.1, 0, 0]], 'noise.enabled': [True, False]}},
    })  # fmt: skip
    assert c.seeds == (4, 5, 6) and c.seeds_of(c.variants[3]) == (4, 5, 6)
    assert [v.overlay for v in c.variants] == [
        {'current': [0, 0, 0], 'noise.enabled': True}, {'current': [0, 0, 0], 'noise.enabled': False},
        {'current': [0.1, 0, 0], 'noise.enabled': True}, {'current': [0.1, 0, 0], 'noise.enabled': False},
    ]  # fmt: skip
    spec = {'scenarios': ['station_keeping'], 'seeds': {'count': 2, 'start': 1, 'per_variant': True},
            'variants': {'grid': {'noise.enabled': [True, False]}}}  # fmt: skip
    c = parse_campaign(spec)
    assert [c.seeds_of(v) for v in c.variants] == [(1, 2), (3, 4)]
    from sim.campaign import plan

    assert [j.run_id for j in plan(c, Path('/tmp/x'))] == [
        'station_keeping-v000-s1', 'station_keeping-v000-s2', 'station_keeping-v001-s3', 'station_keeping-v001-s4'
    ]  # fmt: skip


@pytest.mark.parametrize(
    ('change', 'message'),
    [
        ({'bogus': 1}, 'bogus: unknown key'),
        ({'scenarios': ['no_such']}, 'no_such: no such scenario'),
        ({'seeds': [1, 1]}, 'a seed is given twice'),
        ({'variants': {'random': {'count': 2, 'parameters': {'duration': {'uniform': [5, 2]}}}}}, 'lower bound'),
        ({'variants': {'random': {'count': 2, 'parameters': {'duration': {'gauss': [5, 2]}}}}}, 'exactly one of'),
        ({'variants': {'grid': {'rates.dvl': [20.0, 33.0]}}}, 'variant rates.dvl=33.0 of station_keeping'),
        ({'variants': {'grid': {'rates.dvl': [20.0, 33.0]}}}, 'must divide the plant rate'),
        ({'set': {'duration': -1}}, 'duration'),
        ({'acceptance': {'final_position_error_m': {'p42': 1}}}, 'unknown statistic'),
        ({'acceptance': {'nope': {'p95': 1}}}, 'acceptance.nope: unknown metric'),
        ({'worst': {'by': 'nope'}}, 'worst.by'),
        # a misspelt plant key of a variant: refused before any run, with the key it misspells
        ({'variants': {'grid': {'plant.physics.cdll.scale': [0.9]}}}, 'plant.physics.cdll.scale: unknown key'),
        ({'variants': {'list': [{'set': {'plant.sensors.dvl.latncy': 0.1}}]}}, 'did you mean plant.sensors.dvl'),
    ],
)
def test_a_bad_campaign_is_one_error_naming_the_key(change, message):
    with pytest.raises(CampaignError, match=message.replace('.', r'\.').replace('[', r'\[')):
        parse_campaign({'scenarios': ['station_keeping'], **change}, 'c.yaml')


def test_overlays_dotted_keys_and_set_options():
    assert unflatten_dotted({'a.b': 1, 'a': {'c': 2}, 'd': [1, 2]}) == {'a': {'b': 1, 'c': 2}, 'd': [1, 2]}
    with pytest.raises(ScenarioError, match='a.b: given twice'):
        unflatten_dotted({'a.b': 1, 'a': {'b': 2}})
    assert parse_set_options(['duration=2.5', 'current=[0.1, 0, 0]', 'noise.enabled=false']) == {
        'duration': 2.5, 'current': [0.1, 0, 0], 'noise.enabled': False
    }  # fmt: skip
    with pytest.raises(ScenarioError, match='expected KEY=VALUE'):
        parse_set_options(['duration'])
    s = load_scenario('station_keeping', {'duration': 2.5, 'current': [0.1, 0.0, 0.0], 'rates.dvl': 10.0})
    assert (s.duration, s.rates.dvl, s.current_ned.tolist()) == (2.5, 10.0, [0.1, 0.0, 0.0])
    with pytest.raises(ScenarioError, match='rates.bogus: unknown key'):
        load_scenario('station_keeping', {'rates.bogus': 1})


def test_sim_run_takes_set_options(tmp_path, capsys):
    assert sim('run', 'station_keeping', '--out', str(tmp_path), '--no-plots', '--json', '--set', 'duration=2.5') == 0
    assert json.loads(capsys.readouterr().out)['duration_s'] == 2.5
    assert sim('run', 'station_keeping', '--out', str(tmp_path), '--set', 'rates.bogus=1') == 2
    assert 'rates.bogus: unknown key' in capsys.readouterr().err
    assert sim('run', 'station_keeping', '--out', str(tmp_path), '--set', 'plant.physics.thrusters.T3.angle_deg=0') == 2
    assert 'did you mean plant.physics.thrusters.T3.angles_deg?' in capsys.readouterr().err


# -- running campaigns --------------------------------------------------------------------------------------
@pytest.fixture(scope='module')
def tiny(tmp_path_factory):
    """The tiny campaign run with 1 and with 2 local workers."""
    pytest.importorskip('distributed')
    base = tmp_path_factory.mktemp('campaign')
    path = write_campaign(base / 'tiny.yaml', TINY)
    outs = {}
    for workers in (1, 2):
        out = base / f'w{workers}'
        assert sim('campaign', str(path), '--out', str(out), '--workers', str(workers), '--json') == 0
        outs[workers] = out
    return path, outs


def test_campaign_rows_summary_and_determinism_across_worker_counts(tiny, capsys):
    _, outs = tiny
    rows = read_results(outs[2] / 'results.csv')
    assert len(rows) == 8 and {r['status'] for r in rows} == {'ok'}
    assert {(r['scenario'], r['variant'], r['seed']) for r in rows} == {
        (s, v, seed) for s in ('station_keeping', 'simulation1') for v in ('still', 'current') for seed in (1, 2)
    }
    assert {json.dumps(r['param:current']) for r in rows} == {'null', '[0.05, 0.02, 0.0]'}
    # Plants differ: the current changes the errors; seeds differ: the noise changes them.
    m = metrics_by_run(outs[2])
    assert m['simulation1-v000-s1'] != m['simulation1-v001-s1'] != m['simulation1-v001-s2']
    assert metrics_by_run(outs[1]) == m  # identical per-run metrics with 1 and 2 workers
    assert len({r['worker'] for r in read_results(outs[2] / 'results.csv')}) == 2
    summary = json.loads((outs[2] / 'summary.json').read_text())
    sk = [r['rms_position_error_m'] for r in rows if r['scenario'] == 'station_keeping']
    got = summary['stats']['station_keeping']['rms_position_error_m']
    assert got['p95'] == pytest.approx(float(np.percentile(sk, 95)), abs=1e-6) and got['max'] == max(sk)
    item = summary['acceptance']['simulation1']['p95 final_position_error_m']
    assert item['threshold'] == 0.05 and item['passed'] is (item['value'] <= 0.05)
    assert summary['acceptance']['simulation1']['failed_runs'] == {
        'metric': 'failed_runs', 'stat': 'count', 'threshold': 0, 'value': 0, 'passed': True
    }  # fmt: skip
    worst = sorted(rows, key=lambda r: -r['rms_position_error_m'])[:2]
    assert [w['run_id'] for w in summary['worst_runs']] == [w['run_id'] for w in worst]
    for w in worst:
        assert (outs[2] / 'runs' / w['run_id'] / 'errors.png').stat().st_size > 1000


def test_each_row_reruns_alone_with_its_command(tiny, tmp_path):
    _, outs = tiny
    row = next(r for r in read_results(outs[2] / 'results.csv') if r['run_id'] == 'simulation1-v001-s2')
    argv = shlex.split(row['command'])
    assert argv[:4] == ['python', '-m', 'sim', 'run'] and '--set' in argv and 'current=[0.05,0.02,0.0]' in argv
    argv[argv.index('--out') + 1] = str(tmp_path / 'rerun')
    env = {**os.environ, 'PYTHONPATH': str(ROOT)}
    proc = subprocess.run([sys.executable, *argv[1:], '--no-plots', '--json'], capture_output=True, text=True,
                          env=env, timeout=120)  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    metrics = json.loads(proc.stdout)
    for key in METRIC_COLUMNS:
        if key in metrics:
            assert metrics[key] == row[key], key


def test_resume_after_a_kill_runs_only_the_missing_runs(tiny, tmp_path, capsys):
    path, outs = tiny
    out = tmp_path / 'killed'
    shutil.copytree(outs[2], out)
    lines = (out / 'results.csv').read_text().splitlines(keepends=True)
    kept = lines[:6]  # header + 5 finished runs
    (out / 'results.csv').write_text(''.join(kept) + lines[6][:25])  # and a line torn by the kill
    assert sim('campaign', str(path), '--out', str(out), '--workers', '1') == 2
    assert '--resume' in capsys.readouterr().err
    assert sim('campaign', str(path), '--out', str(out), '--workers', '1', '--resume', '--json') == 0
    after = (out / 'results.csv').read_text().splitlines(keepends=True)
    assert after[:6] == kept and len(after) == 9  # finished rows untouched, three runs added
    assert metrics_by_run(out) == metrics_by_run(outs[2])
    changed = write_campaign(tmp_path / 'changed.yaml', {**TINY, 'seeds': [1, 3]})
    assert sim('campaign', str(changed), '--out', str(out), '--resume') == 2
    assert 'different plan' in capsys.readouterr().err


# Dask servers always start an HTTP server (the scheduler's on port 8787 of every interface by default)
LOOPBACK_HTTP = ('--no-dashboard', '--dashboard-address', '127.0.0.1:0')


def _dask_cli(*args: str) -> list[str]:
    exe = Path(sys.executable).with_name('dask')
    return [str(exe), *args] if exe.exists() else [sys.executable, '-m', 'dask', *args]


def test_campaign_on_a_separately_started_dask_cluster(tiny, tmp_path):
    from dask.distributed import Client

    path, outs = tiny
    port = free_port()
    address = f'tcp://127.0.0.1:{port}'
    env = {**os.environ, 'PYTHONPATH': str(ROOT)}
    procs = [subprocess.Popen(_dask_cli('scheduler', '--host', '127.0.0.1', '--port', str(port), *LOOPBACK_HTTP),
                              env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)]  # fmt: skip
    try:
        for _ in range(2):
            procs.append(subprocess.Popen(
                _dask_cli('worker', address, '--nthreads', '1', '--host', '127.0.0.1', *LOOPBACK_HTTP),
                env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
            ))  # fmt: skip
        deadline = time.monotonic() + 60
        while True:
            try:
                with Client(address, timeout='5s') as client:
                    client.wait_for_workers(2, timeout=60)
                break
            except OSError:
                if time.monotonic() > deadline:
                    raise
                time.sleep(0.5)
        out = tmp_path / 'remote'
        assert sim('campaign', str(path), '--out', str(out), '--scheduler', address, '--no-report', '--json') == 0
        assert metrics_by_run(out) == metrics_by_run(outs[2])
        workers = {r['worker'] for r in read_results(out / 'results.csv')}
        assert len(workers) == 2 and all(w.startswith('tcp://127.0.0.1:') for w in workers)
    finally:
        for p in reversed(procs):
            p.terminate()
        for p in procs:
            try:
                p.wait(timeout=20)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()


# -- the report in a real headless browser ------------------------------------------------------------------
HARNESS = """<!DOCTYPE html><html><body><pre id="result">pending</pre>
<iframe id="page" src="REPORT" width="1200" height="900"></iframe>
<script>
window.addEventListener('load', () => {
  const doc = document.getElementById('page').contentDocument;
  const images = Array.from(doc.images).map(i => ({alt: i.alt, complete: i.complete, w: i.naturalWidth}));
  const refs = Array.from(doc.querySelectorAll('[src],[href]'))
    .map(e => e.getAttribute('src') || e.getAttribute('href'));
  const scripts = doc.querySelectorAll('script').length;
  document.getElementById('result').textContent = JSON.stringify({title: doc.title, images, refs, scripts});
});
</script></body></html>
"""


def open_in_chromium(chromium: str, report: Path, work: Path) -> tuple[dict, list[str]]:
    """Load ``report`` in headless chromium (inside a harness page that inspects it once loaded): what the page
    holds, and the console lines chromium logged for the report itself."""
    work.mkdir(parents=True, exist_ok=True)
    harness = work / 'harness.html'
    harness.write_text(HARNESS.replace('REPORT', report.resolve().as_uri()), encoding='utf-8')
    proc = subprocess.run(
        [chromium, '--headless', '--no-sandbox', '--disable-gpu', '--disable-background-networking',
         '--disable-component-update', '--disable-sync', '--no-first-run', f'--user-data-dir={work / "profile"}',
         '--enable-logging=stderr', '--v=0', '--allow-file-access-from-files', '--virtual-time-budget=15000',
         '--dump-dom', harness.as_uri()],
        capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr[-2000:]
    start = proc.stdout.index('<pre id="result">') + len('<pre id="result">')
    import html as html_module

    result = json.loads(html_module.unescape(proc.stdout[start : proc.stdout.index('</pre>', start)]))
    console = [ln for ln in proc.stderr.splitlines() if 'CONSOLE' in ln and report.name in ln]
    return result, console


def test_report_opens_offline_in_chromium_every_image_loads_and_nothing_is_logged(tiny, chromium, tmp_path):
    _, outs = tiny
    report = outs[2] / 'report.html'
    text = report.read_text(encoding='utf-8')
    assert 'http://' not in text and 'https://' not in text
    result, console = open_in_chromium(chromium, report, tmp_path / 'good')
    assert result['title'] == 'campaign tiny' and result['scripts'] == 0
    # 6 metric distributions + 3 figures for each of the 2 worst runs
    assert len(result['images']) == 6 + 2 * 3
    assert all(i['complete'] and i['w'] > 100 for i in result['images']), result['images']
    assert all(r.startswith('data:image/png;base64,') for r in result['refs'])
    assert console == []
    for item in ('p95 final_position_error_m', 'max max_thrust_violation_n', 'failed_runs'):
        assert item in text
    assert text.count('Rerun alone: <code>python -m sim run') == 2

    # The probes can fail: a copy with a broken image, a missing file and a script error is caught.
    broken = tmp_path / 'broken.html'
    broken.write_text(text.replace('</body>', '<img alt="bad" src="data:image/png;base64,AAAA">'
                                   '<img alt="gone" src="no_such.png"><script>console.error("boom")</script>'
                                   '</body>'), encoding='utf-8')  # fmt: skip
    result, console = open_in_chromium(chromium, broken, tmp_path / 'bad')
    bad = {i['alt']: i['w'] for i in result['images'] if i['alt'] in ('bad', 'gone')}
    assert bad == {'bad': 0, 'gone': 0}
    assert len(console) == 1 and '"boom"' in console[0]


def test_compare_two_campaigns_and_two_runs(tiny, tmp_path, capsys):
    _, outs = tiny
    assert sim('compare', str(outs[1]), str(outs[2]), '--json') == 0
    result = json.loads(capsys.readouterr().out)
    assert result['kind'] == 'campaign' and result['runs'] == [8, 8]
    rms = result['stats']['simulation1']['rms_position_error_m']
    assert rms['a'] == rms['b'] and rms['a']['runs'] == 4  # 1 and 2 workers: the same campaign
    a, b = outs[2] / 'runs' / 'simulation1-v000-s1', outs[2] / 'runs' / 'simulation1-v001-s1'
    assert sim('compare', str(a), str(b), '--out', str(tmp_path / 'cmp'), '--json') == 0
    result = json.loads(capsys.readouterr().out)
    rows = {r['run_id']: r for r in read_results(outs[2] / 'results.csv')}
    m = result['metrics']['rms_position_error_m']
    assert (m['a'], m['b']) == (rows[a.name]['rms_position_error_m'], rows[b.name]['rms_position_error_m'])
    assert m['b_minus_a'] == pytest.approx(m['b'] - m['a'], abs=1e-6)
    page = (tmp_path / 'cmp' / 'compare.html').read_text()
    assert page.count('<img alt="comparison figure" src="data:image/png;base64,') == 2
    assert sim('compare', str(outs[2]), str(a)) == 2
    assert 'compare two runs or two campaigns' in capsys.readouterr().err


def test_shipped_campaigns_validate_and_robustness_covers_the_issue():
    from importlib import resources

    from sim.campaign import load_campaign, plan

    root = resources.files('sim') / 'campaigns'
    names = sorted(e.name for e in root.iterdir() if e.name.endswith('.yaml'))
    assert 'robustness.yaml' in names
    for name in names:
        c = load_campaign(Path(str(root / name)))  # every run is a valid scenario
        assert plan(c, Path('/tmp/x'))
    c = load_campaign(Path(str(root / 'robustness.yaml')))
    assert set(c.scenarios) == {'simulation1', 'prequalification', 'station_keeping'}
    assert c.variant_kind == 'random' and len(c.variants) >= 50
    jobs = plan(c, Path('/tmp/x'))
    assert len({j.payload['seed'] for j in jobs}) == len(c.variants)  # each plant its own seed
    assert c.acceptance == {
        'final_position_error_m': {'p95': 0.05}, 'final_attitude_error_deg': {'p95': 2.0},
        'rms_position_error_m': {'p95': 0.10}, 'max_thrust_violation_n': {'max': 0.0},
    }  # fmt: skip


def test_a_campaign_killed_mid_run_loses_nothing_with_resume(tiny, tmp_path):
    """SIGKILL to the whole campaign (client and workers) while it writes rows; --resume completes it."""
    import signal

    path, outs = tiny
    out = tmp_path / 'killed'
    env = {**os.environ, 'PYTHONPATH': str(ROOT)}
    cmd = [sys.executable, '-m', 'sim', 'campaign', str(path), '--out', str(out), '--workers', '1', '--no-report']
    proc = subprocess.Popen(cmd, env=env, start_new_session=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline:
            results = out / 'results.csv'
            if results.exists() and results.read_text().count('\n') >= 3:  # header + 2 runs
                break
            time.sleep(0.05)
        os.killpg(proc.pid, signal.SIGKILL)
    finally:
        proc.wait(timeout=30)
    done = len(read_results(out / 'results.csv'))
    assert 2 <= done < 8
    proc = subprocess.run([*cmd, '--resume', '--json'], env=env, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert json.loads(proc.stdout)['finished'] == 8
    assert metrics_by_run(out) == metrics_by_run(outs[2])
