"""scripts/check_mutants.py stays applicable: every mutant's text is in its file exactly once.

(A refactor once removed the text of the first mutant, and the check stopped at it.)
"""

import importlib.util
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def _mutants():
    spec = importlib.util.spec_from_file_location('check_mutants', ROOT / 'scripts'
                                                  / 'check_mutants.py')
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)  # main() runs only as a script
    return module.M


@pytest.mark.parametrize('mutant', _mutants(), ids=lambda m: m[0])
def test_each_mutant_applies_to_its_file_once_and_names_existing_tests(mutant):
    name, path, original, broken, tests = mutant
    text = (ROOT / path).read_text(encoding='utf-8')
    assert text.count(original) == 1, f'{name}: its text is in {path} {text.count(original)} times'
    assert original != broken and tests
    for test in tests:
        file, _, func = test.partition('::')
        func = func.split('[')[0]  # a parametrized test's id names one of its cases
        source = (ROOT / file).read_text(encoding='utf-8')
        assert not func or f'def {func}(' in source, f'{name}: no test {test}'


def test_mutant_names_are_unique():
    names = [m[0] for m in _mutants()]
    assert len(names) == len(set(names)) >= 45
