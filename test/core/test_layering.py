"""The package's layering: one direction of dependence, and a core that never needs ROS.

mechanics -> runtime -> io -> identification -> teleop -> nodes -> demo -> cli (and batch/,
which runs cli's commands): a module imports only from its own layer or the layers before
it. The test reads every module's imports (top level and inside functions) from its
source, so a lazy import cannot hide.
"""

import ast
from pathlib import Path
import subprocess
import sys
import textwrap

import pytest


PACKAGE_DIR = Path(__file__).resolve().parents[2] / 'tissue_sim_ros'
LAYERS = (
    'core.mechanics',
    'core.runtime',
    'core.io',
    'core.identification',
    'core.teleop',
    'nodes',
    'demo',
    'cli',
)
ROS_MODULES = (
    'rclpy',
    'rosidl_runtime_py',
    'rcl_interfaces',
    'geometry_msgs',
    'std_msgs',
    'std_srvs',
    'diagnostic_msgs',
    'visualization_msgs',
    'builtin_interfaces',
)


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(PACKAGE_DIR.parent).with_suffix('').parts)
    if parts[-1] == '__init__':
        parts.pop()
    return '.'.join(parts)


def _imports(path: Path, source: str | None = None) -> list[tuple[int, str]]:
    """(line, absolute module) for every import in ``path``, relative ones resolved."""
    source = path.read_text(encoding='utf-8') if source is None else source
    name = _module_name(path)
    package = name if path.name == '__init__.py' else name.rpartition('.')[0]
    found = []
    for node in ast.walk(ast.parse(source, str(path))):
        if isinstance(node, ast.Import):
            found += [(node.lineno, a.name) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split('.')[: len(package.split('.')) - node.level + 1]
                mod = '.'.join(base + ([node.module] if node.module else []))
            else:
                mod = node.module or ''
            found.append((node.lineno, mod))
            # `from pkg import module` depends on pkg.module
            found += [(node.lineno, f'{mod}.{a.name}') for a in node.names]
    return found


# batch/ runs the command line's commands over many inputs: part of the cli layer
SAME_LAYER = {'batch': 'cli'}


def _layer(module: str) -> int | None:
    """Rank of a tissue_sim_ros module in LAYERS; None for the package roots (facades)."""
    rest = module.removeprefix('tissue_sim_ros').lstrip('.')
    for alias, layer in SAME_LAYER.items():
        if rest == alias or rest.startswith(alias + '.'):
            rest = layer
    for rank in range(len(LAYERS) - 1, -1, -1):
        if rest == LAYERS[rank] or rest.startswith(LAYERS[rank] + '.'):
            return rank
    return None


MODULES = sorted(PACKAGE_DIR.rglob('*.py'))


def test_every_module_belongs_to_a_layer():
    roots = {'tissue_sim_ros', 'tissue_sim_ros.core', 'tissue_sim_ros.errors'}
    homeless = [
        _module_name(p)
        for p in MODULES
        if _layer(_module_name(p)) is None and _module_name(p) not in roots
    ]
    assert not homeless, f'modules outside every layer {LAYERS}: {homeless}'
    flat = [p.name for p in (PACKAGE_DIR / 'core').glob('*.py') if p.name != '__init__.py']
    assert not flat, f'core/ holds only layer subpackages; found {flat}'


@pytest.mark.parametrize('path', MODULES, ids=lambda p: _module_name(p))
def test_imports_point_only_to_earlier_layers(path):
    own = _layer(_module_name(path))
    if own is None:  # a facade: tissue_sim_ros.core re-exports mechanics only
        own = LAYERS.index('core.mechanics') if _module_name(path).endswith('core') else -1
    wrong = []
    for line, mod in _imports(path):
        if not mod.startswith('tissue_sim_ros'):
            if own < LAYERS.index('nodes') and mod.split('.')[0] in ROS_MODULES:
                wrong.append(f'{path.name}:{line} imports {mod} (the core is ROS-free)')
            continue
        target = _layer(mod)
        if mod == 'tissue_sim_ros.core':
            target = LAYERS.index('core.mechanics')
        if target is not None and target > own:
            wrong.append(
                f'{path.name}:{line} imports {mod} (layer {LAYERS[target]} '
                f'stands after {LAYERS[own] if own >= 0 else "the package root"})'
            )
    assert not wrong, '\n'.join(wrong)


def test_the_checker_sees_a_wrong_import():
    """A mechanics module importing identification (relatively) or rclpy is caught."""
    probe = PACKAGE_DIR / 'core' / 'mechanics' / 'probe.py'
    imports = {
        m for _, m in _imports(probe, 'import rclpy\nfrom ..identification import fitting\n')
    }
    assert {'rclpy', 'tissue_sim_ros.core.identification.fitting'} <= imports
    assert _layer('tissue_sim_ros.core.identification.fitting') > _layer(_module_name(probe))


def test_core_runs_with_rclpy_blocked():
    code = textwrap.dedent(f"""
        import importlib, pkgutil, sys
        for name in {ROS_MODULES!r}:
            sys.modules[name] = None  # import of these now raises ImportError
        import numpy as np
        import tissue_sim_ros.core as core
        for info in pkgutil.walk_packages(core.__path__, 'tissue_sim_ros.core.'):
            importlib.import_module(info.name)
        t = np.linspace(0, 1, 101)
        r = core.simulate(core.preset('wiechert-nonlinear'),
                          core.parameter_set_named('takacs-nonlinear'), t, 4e-3 * t)
        assert r.force_N[-1] > 0.1
        assert not any(m == 'rclpy' or m.startswith('rclpy.') for m in sys.modules
                       if sys.modules[m] is not None)
        print('ok')
        """)
    out = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip().endswith('ok')


#: a line of code for _in_a_fresh_interpreter: prints which of numba and scipy are loaded
PRINT_LOADED = 'print(sorted(m for m in ("numba", "scipy") if m in sys.modules))'


def _in_a_fresh_interpreter(code: str) -> list[str]:
    """Run ``code`` (``sys`` imported) in a new interpreter; its output lines."""
    r = subprocess.run([sys.executable, '-c', 'import sys\n' + code], capture_output=True,
                       text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    return r.stdout.strip().splitlines()


def test_a_process_that_needs_no_mechanics_does_not_load_numba_or_scipy():
    """The package front imports on first use: a bag writer or a link does not pay for numba.

    delay_node's import went from 0.97 to 0.55 s this way (python -X importtime), and the
    bag writers the tests kill start as fast; the names still import as before.
    """
    lines = _in_a_fresh_interpreter(
        'import tissue_sim_ros.core.io.bag_write, tissue_sim_ros.core.runtime.latency,'
        ' tissue_sim_ros.core.io.config_files\n'
        f'{PRINT_LOADED}\n'
        'from tissue_sim_ros.core import Stepper, preset, __all__ as front\n'
        'import tissue_sim_ros.core as c\n'
        'print(Stepper.__module__, all(getattr(c, n) is not None for n in front))')
    assert lines == ['[]', 'tissue_sim_ros.core.mechanics.simulate True']


def test_the_help_and_record_help_load_no_mechanics():
    """`tissue-sim --help` (0.08 s, 1.3 s before) and `record --help` import no numba or scipy.

    main() builds only the command it runs (cli.build_parser(only=...)).
    """
    lines = _in_a_fresh_interpreter(
        'from tissue_sim_ros import cli\n'
        'for argv in (["--help"], ["record", "--help"], ["link-report", "--help"]):\n'
        '    try:\n        cli.main(argv)\n    except SystemExit as e:\n'
        '        assert e.code == 0, e.code\n'
        + PRINT_LOADED)
    text = '\n'.join(lines)
    assert 'usage: tissue-sim record' in text and 'positional arguments' in text
    assert lines[-1] == '[]'
