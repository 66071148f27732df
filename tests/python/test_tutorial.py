"""docs/tutorial.md runs as it stands: its Python blocks, in order, from the repository root."""
from __future__ import annotations

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def test_the_tutorial_runs(tmp_path, monkeypatch):
    text = (ROOT / "docs" / "tutorial.md").read_text()
    blocks = re.findall(r"```python\n(.*?)```", text, flags=re.S)
    assert len(blocks) >= 5
    monkeypatch.chdir(ROOT)
    namespace: dict = {}
    out = ROOT / "out" / "tutorial"
    for block in blocks:
        exec(compile(block, "docs/tutorial.md", "exec"), namespace)
    assert namespace["result"].any_violation
    assert (out / "summary.json").exists() and any(out.glob("figures/*.png"))
    assert abs(namespace["controlled"].res_bus.vm_pu.min()
               - namespace["step"]["after"]["vm_min_pu"]) < 1e-6
