"""scripts/symmetry_gain.py: the paired gain of averaging runs over the grid's symmetries."""

import json

import pytest
from conftest import load_script


def _script():
    return load_script("symmetry_gain")


def _write(path, run, symmetry, fractions):
    rows = [
        {"preference": w, "fraction_of_optimum": f}
        for w, f in zip(([1.0, 0.0], [0.5, 0.5]), fractions, strict=True)
    ]
    path.write_text(json.dumps({"run": run, "symmetry": symmetry, "results": rows}))
    return str(path)


def test_the_table_pairs_each_run_with_itself(tmp_path, capsys):
    plain = [(0.96, 0.94), (0.97, 0.95), (0.98, 0.93)]
    gain = [(0.01, 0.02), (0.01, 0.01), (0.01, 0.03)]
    files = []
    for i, (base, up) in enumerate(zip(plain, gain, strict=True)):
        files.append(_write(tmp_path / f"n{i}.json", f"r{i}", "none", base))
        files.append(
            _write(
                tmp_path / f"d{i}.json",
                f"r{i}",
                "dihedral",
                [b + u for b, u in zip(base, up, strict=True)],
            )
        )
    _script().main(files)
    out = capsys.readouterr().out
    assert "| none | 3 | 97.0 ± 2.5 | 94.0 ± 2.5 | 95.5 ± 1.2 | 94.0 ± 2.5 |" in out
    # [1,0]: +1 point in every run, so its interval has no width and its p is 0
    assert "| dihedral | none | [1,0] | +1.00 | [+1.00, +1.00] | 0 |" in out
    assert "| dihedral | none | [0.5,0.5] | +2.00 |" in out
    # an unpaired set is refused
    with pytest.raises(SystemExit, match="has runs"):
        _script().main(files[:-1])
