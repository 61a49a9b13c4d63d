"""The documentation's notebook (docs/tutorial/python.md) runs as written: its ``python``
blocks run in order in one namespace, in a fresh folder, and each ``text`` block right under
one is what that block must print, line for line."""

import contextlib
import io
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
pytestmark = pytest.mark.cosim
CELL = re.compile(r"```python\n(.*?)```(?:\s*```text\n(.*?)```)?", re.S)


def cells(page: Path):
    """(code, expected output or None) of every python block of ``page``."""
    return [(code, out) for code, out in CELL.findall(page.read_text())]


def test_the_python_tutorial_runs_as_written(fmu_dir, tmp_path, monkeypatch):
    import matplotlib

    matplotlib.use("Agg")
    page = ROOT / "docs" / "tutorial" / "python.md"
    blocks = cells(page)
    assert len(blocks) >= 8 and sum(out is not None for _, out in blocks) >= 6
    monkeypatch.chdir(tmp_path)
    ns: dict = {}
    for i, (code, expected) in enumerate(blocks, 1):
        buf = io.StringIO()
        with contextlib.redirect_stdout(buf):
            exec(compile(code, f"{page.name} block {i}", "exec"), ns)
        if expected is not None:
            got = [ln.rstrip() for ln in buf.getvalue().rstrip("\n").split("\n")]
            assert got == [ln.rstrip() for ln in expected.rstrip("\n").split("\n")], f"block {i}:\n{code}"
    assert (tmp_path / "residual.png").stat().st_size > 10_000  # the plot cell drew something
    assert (tmp_path / "out" / "covert1" / "figures" / "trajectories.png").is_file()
