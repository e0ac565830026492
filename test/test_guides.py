"""Every block of commands the README and the guides show is run by a test (or is the set-up).

A guide that gains a block no test runs fails here: add the block to ``RUN_BY`` with the
test that runs it as written.
"""

import re

from guides import all_blocks, block, GUIDES, ROOT, text
import pytest

# (guide, heading) -> the test that runs that block as written
RUN_BY = {
    ('README.md', '## Quick start (fresh machine, Python 3.11)'):
        'test/test_packaging.py::test_ci_runs_readme_test_command',
    ('README.md', '## The nodes'):
        'test/ros/test_guides_ros.py::test_tissue_force_node_lines_start_the_node_as_written',
    ('README.md', '## Using the core'): 'test/test_readme.py::test_readme_python_examples_run',
    ('README.md', '### Command line'):
        'test/test_readme.py::test_readme_simulate_command_runs_as_written',
    ('docs/batch.md', '# Batch runs: many recordings, one command'):
        'test/test_batch.py::test_the_batch_guide_runs_as_written',
    ('docs/bags.md', '# Bags (rosbag2 MCAP)'):
        'test/ros/test_readme_ros.py::test_readme_bag_commands_run_as_written',
    ('docs/development.md', '## The mutation check'):
        'test/test_guides.py::test_development_commands_run_as_written',
    ('docs/development.md', '## The demo report in a browser'):
        'test/core/test_cli.py::test_demo_report_in_a_real_browser',
    ('docs/diagnosis.md', '# Diagnosis: what is the model missing?'):
        'test/test_readme.py::test_readme_diagnosis_commands_run_as_written',
    ('docs/diagnosis.md', '## On data it was not tuned on: the grid'):
        'test/test_guides.py::test_grid_synth_command_runs_as_written',
    ('docs/effects.md', '## Worked example: friction in the port'):
        'test/test_guides.py::test_effects_guide_commands_run_as_written_with_its_figures',
    ('docs/effects.md', "### The effect's file"):
        'test/test_guides.py::test_effects_guide_shows_the_example_file',
    ('docs/effects.md', '## An element law: a shear-thinning surface film'):
        'test/test_guides.py::test_effects_guide_shows_the_element_law',
    ('docs/effects.md',
     '## A real tissue the catalog was not written for: passive cardiac muscle'):
        'test/test_guides.py::test_muscle_diagnosis_runs_as_written_with_its_figures',
    ('docs/materials.md', '# Real materials: the phantom database'):
        'test/test_guides.py::test_materials_commands_run_as_written',
    ('docs/materials.md', '## Real-material presets for the node'):
        'test/ros/test_guides_ros.py::test_tissue_force_node_lines_start_the_node_as_written',
    ('docs/nodes.md', '## In a ROS 2 workspace'):
        'test/ros/test_readme_ros.py::'
        'test_readme_workspace_ros2_run_lines_start_the_installed_executables',
    ('docs/nodes.md', '## Without a ROS install'):
        'test/ros/test_guides_ros.py::test_tissue_force_node_lines_start_the_node_as_written',
    ('docs/teleop.md', '# Model-mediated teleoperation'):
        'test/test_readme.py::'
        'test_readme_teleop_bench_command_runs_as_written_and_matches_its_table',
    ('docs/teleop.md', '## A prior for the first touch, on the bench'):
        'test/test_readme.py::test_teleop_guide_prior_command_runs_as_written_with_its_figures',
}


def _blocks():
    return [(g, h) for g in GUIDES for h, _lang, _body in all_blocks(g)]


def test_every_block_of_every_guide_is_run_by_a_named_test_that_exists():
    blocks = _blocks()
    assert len(blocks) >= 10 and len(set(blocks)) == len(blocks), (
        'one runnable block per heading, please: ' + repr(blocks))
    assert set(blocks) == set(RUN_BY), (
        f'blocks without a test: {sorted(set(blocks) - set(RUN_BY))}; '
        f'tests for blocks that are gone: {sorted(set(RUN_BY) - set(blocks))}')
    for test in set(RUN_BY.values()):
        path, name = test.split('::')
        source = (ROOT / path).read_text(encoding='utf-8')
        assert re.search(rf'^def {name}\(', source, flags=re.M), f'{test} does not exist'


def test_every_guide_is_linked_from_the_readme_and_links_resolve():
    readme = text('README.md')
    for guide in GUIDES[1:]:
        assert f']({guide})' in readme, f'README does not link {guide}'
    for guide in GUIDES:
        base = (ROOT / guide).parent
        for target in re.findall(r'\]\(([^)#:\s]+)(?:#[^)]*)?\)', text(guide)):
            assert (base / target).exists(), f'{guide}: broken link {target}'


def test_the_readme_is_short_and_current():
    readme = text('README.md')
    assert len(readme.splitlines()) <= 300
    # current figures only: no placeholders, no history of earlier runs
    for stale in ('session ', 'previous', 'earlier run', 'the run before', 'today:'):
        assert stale not in readme.lower(), stale
    assert not re.search(r'\b[A-Z]{3,}_[A-Z_]+\b', readme.replace('ROS_', '')), (
        'a placeholder is left in the README')
    assert (ROOT / 'CHANGELOG.rst').is_file()


@pytest.fixture
def cli(tmp_path):
    from cli_run import run_cli

    def run(args, cwd=tmp_path, timeout=600):  # timeout: the subprocess one; none applies here
        return run_cli(args, cwd)
    return run


def _cmds(guide, heading):
    from guides import block, commands

    return commands(block(guide, heading))


def test_grid_synth_command_runs_as_written(cli, tmp_path):
    import shlex

    import numpy as np

    (cmd,) = _cmds('docs/diagnosis.md', '## On data it was not tuned on: the grid')
    args = shlex.split(cmd)
    assert args[:2] == ['tissue-sim', 'synth']
    r = cli(args[1:])
    assert r.returncode == 0, r.stdout + r.stderr
    data = np.genfromtxt(tmp_path / 'd.csv', delimiter=',', names=True, dtype=None,
                         encoding='utf-8')
    t = np.asarray(data['time_s'], float)
    # --rate-hz 250: samples 4 ms apart within each experiment
    steps = np.diff(t)
    assert np.median(steps[steps > 0]) == pytest.approx(0.004, rel=1e-6)


def test_materials_commands_run_as_written(cli, tmp_path):
    import json
    import shlex

    cmds = _cmds('docs/materials.md', '# Real materials: the phantom database')
    assert [shlex.split(c)[1] for c in cmds] == ['materials', 'materials']
    for cmd in cmds:  # from the repository root: its data paths, the outputs in tmp_path
        args = [str(ROOT / a) if a.startswith('test/data/') else a for a in shlex.split(cmd)]
        r = cli(args[1:])
        assert r.returncode == 0, r.stdout + r.stderr
    one = json.loads((tmp_path / 'ef30.json').read_text())
    both = json.loads((tmp_path / 'mat.json').read_text())
    entry = one['phantoms']['EF30_0T']
    assert one['stress'] == 'engineering' and len(entry['laws']) == 11 and entry['best_law']
    assert both['stress'] == 'both' and any((tmp_path / 'mat').glob('*.png'))


def test_development_commands_run_as_written(tmp_path):
    import shlex
    import subprocess
    import sys

    (cmd,) = _cmds('docs/development.md', '## The mutation check')
    args = shlex.split(cmd)
    assert args[0] == '.venv/bin/python' and args[1] == 'scripts/check_mutants.py'
    r = subprocess.run([sys.executable, *args[1:]], cwd=ROOT, capture_output=True, text=True,
                       timeout=120)
    assert r.returncode == 0, r.stderr
    n = int(re.search(r'^(\d+) mutants$', r.stdout, flags=re.M).group(1))
    guide = text('docs/development.md')
    assert f'It holds {n} mutants' in guide.replace('\n', ' '), 'the guide states another count'


def test_effects_guide_commands_run_as_written_with_its_figures(cli, tmp_path):
    """The worked example: a user effect the catalog lacks, found once it is loaded."""
    import json
    import shlex

    cmds = _cmds('docs/effects.md', '## Worked example: friction in the port')
    assert [shlex.split(c)[1] for c in cmds] == ['synth', 'diagnose', 'diagnose']
    for cmd in cmds:  # the example file from the repository, the outputs in tmp_path
        args = [str(ROOT / a) if a.startswith('examples/') else a for a in shlex.split(cmd)]
        r = cli(args[1:])
        assert r.returncode == 0, r.stdout + r.stderr
    catalog = json.loads((tmp_path / 'catalog.json').read_text())
    mine = json.loads((tmp_path / 'mine.json').read_text())
    guide = text('docs/effects.md')
    assert catalog['baseline']['rmse_N'] == pytest.approx(0.01327, rel=2e-3)
    assert catalog['recommended'] == 'rate_dependent_damping'
    (best,) = [c for c in catalog['candidates'] if c['effect'] == catalog['recommended']]
    assert best['rmse_N'] == pytest.approx(0.00997, rel=3e-3) and 'RMSE 9.97 mN' in guide
    assert 'trocar_friction' not in {c['effect'] for c in catalog['candidates']}
    top, second = catalog['residual_signature'][:2]
    assert top['shape'] == 'velocity_sign' and round(100 * top['share']) == 55
    assert round(100 * second['share']) == 3
    rounds = mine['rounds']
    assert [r['recommended'] for r in rounds] == ['trocar_friction', None]
    (found,) = [c for c in rounds[0]['candidates'] if c['effect'] == 'trocar_friction']
    assert found['params']['friction_N'] == pytest.approx(0.0299, abs=5e-5)
    # within one unit of the guide's figure (-10 465.5 today: a rounding at the half would
    # flip with the last digit of the fit)
    assert abs(found['delta_bic'] + 10466) < 1 and 'dBIC \u221210 466' in guide
    assert rounds[1]['baseline']['rmse_N'] == pytest.approx(0.00497, rel=2e-3)
    assert 'Friction of the tool shaft' in rounds[0]['explanation']
    assert any((tmp_path / 'mine').glob('round1_fit.png'))


def test_effects_guide_shows_the_example_file():
    """The code block of the guide is the example file's code, its docstring aside."""
    shown = block('docs/effects.md', "### The effect's file", lang='python')
    source = (ROOT / 'examples' / 'effects' / 'trocar_friction.py').read_text(encoding='utf-8')
    code = source.split('"""', 2)[2].lstrip('\n')
    assert shown == code
    assert 25 <= len([ln for ln in code.splitlines() if ln.strip()]) <= 35


def test_effects_guide_shows_the_element_law():
    """The law in the guide is the example's, its docstring aside (figures: test_element_laws)."""
    shown = block('docs/effects.md', '## An element law: a shear-thinning surface film',
                  lang='python')
    source = (ROOT / 'examples' / 'effects' / 'surface_viscosity.py').read_text(encoding='utf-8')
    start = source.index('def film_force(')
    law = source[start:source.index('\n\n\n', start)]
    lines = law.splitlines()
    assert lines[1].strip().startswith('"""')
    assert shown.rstrip('\n') == '\n'.join([lines[0]] + lines[2:])


def test_muscle_diagnosis_runs_as_written_with_its_figures(cli, tmp_path):
    """Passive cardiac muscle: the springpot ranks first but is not recommended (12 %)."""
    import json
    import shlex

    (cmd,) = _cmds('docs/effects.md',
                   '## A real tissue the catalog was not written for: passive cardiac muscle')
    args = [str(ROOT / a) if a.startswith(('examples/', 'test/data/')) else a
            for a in shlex.split(cmd)]
    r = cli(args[1:])
    assert r.returncode == 0, r.stdout + r.stderr
    d = json.loads((tmp_path / 'titin.json').read_text())
    assert d['baseline']['rmse_N'] == pytest.approx(238.6, abs=0.1)
    assert d['recommended'] is None
    first = min(d['candidates'], key=lambda c: c['delta_bic'])
    assert first['effect'] == 'springpot' and round(first['delta_bic'], 1) == -129.3
    assert first['rmse_N'] == pytest.approx(208.6, abs=0.1)
    assert 'explains only 12 % of the systematic residual' in d['explanation']
    top = d['residual_signature'][0]
    assert top['shape'] == 'velocity' and round(100 * top['share']) == 7
    assert 'Of the simple shapes, the residual is most like' in d['explanation']
    (branch,) = [c for c in d['candidates'] if c['effect'] == 'extra_relaxation']
    assert round(branch['delta_bic']) == -75
