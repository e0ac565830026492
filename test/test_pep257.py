"""ament_pep257 over the package, with numpydoc's convention (the docstrings are numpydoc).

ament's own default asks for the summary on the second line (D213), which numpydoc does not
use; numpy's convention with missing docstrings allowed (D100-D106, as ament allows them)
keeps every other pep257 check.
"""

from pathlib import Path

from ament_pep257.main import main
import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.linter
@pytest.mark.pep257
def test_pep257():
    ignore = ['D100', 'D101', 'D102', 'D103', 'D104', 'D105', 'D106']
    paths = [str(ROOT / p) for p in ('tissue_sim_ros', 'test', 'bench', 'setup.py')]
    rc = main(argv=['--convention', 'numpy', '--add-ignore', *ignore, '--', *paths])
    assert rc == 0, 'Found code style errors / warnings'
