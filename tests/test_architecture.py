"""The package's shape: nothing imports upward (import-linter), and importing it stays light.

The layers contract lives in pyproject.toml ([tool.importlinter]); this test runs
it, so ``make test`` checks it, and shows the checker does catch a broken one.
"""

from __future__ import annotations

import ast
import json
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SRC = ROOT / "src"


def _env():
    env = dict(os.environ)
    env["PYTHONPATH"] = str(SRC) + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
    return env


def _lint(config: Path) -> subprocess.CompletedProcess:
    pytest.importorskip("importlinter")
    code = "import sys; from importlinter.cli import lint_imports; sys.exit(lint_imports(config_filename=sys.argv[1], no_cache=True))"
    return subprocess.run([sys.executable, "-c", code, str(config)], cwd=ROOT, env=_env(), capture_output=True, text=True,
                          timeout=300)


def test_layers_contract_is_kept():
    proc = _lint(ROOT / "pyproject.toml")
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "1 kept, 0 broken" in proc.stdout


def test_the_checker_catches_an_upward_import(tmp_path):
    """The same checker on a contract the code breaks (model above cli: cli imports model) must fail."""
    cfg = tmp_path / "broken.toml"
    cfg.write_text(
        '[tool.importlinter]\nroot_package = "needlebend"\n\n[[tool.importlinter.contracts]]\n'
        'name = "upside down"\ntype = "layers"\nlayers = ["needlebend.model", "needlebend.cli"]\n'
    )
    proc = _lint(cfg)
    assert proc.returncode != 0 and "BROKEN" in proc.stdout.upper(), proc.stdout + proc.stderr


HEAVY = ("scipy.stats", "scipy.optimize", "matplotlib", "skimage", "pydicom", "imageio", "pyigtl", "numba")


def _modules_after(code: str) -> set[str]:
    probe = code + "\nimport json, sys\nprint(json.dumps(sorted(sys.modules)))"
    out = subprocess.run([sys.executable, "-c", probe], env=_env(), capture_output=True, text=True, check=True, timeout=120)
    return set(json.loads(out.stdout.strip().splitlines()[-1]))


def _heavy(mods: set[str]) -> list[str]:
    return sorted(m for m in mods if any(m == h or m.startswith(h + ".") for h in HEAVY))


def test_import_needlebend_loads_no_heavy_library():
    mods = _modules_after("import needlebend")
    assert _heavy(mods) == []
    assert "numpy" not in mods  # the public names load on first use


def test_public_names_still_resolve_lazily():
    mods = _modules_after("import needlebend as nb\nassert nb.LumpedModel(nb.PAPER_NEEDLE).n_links == 50\nnb.identify")
    assert "needlebend.model.lumped" in mods and "needlebend.model.identification" in mods
    assert _heavy(mods) == []


def test_cli_version_imports_neither_numpy_nor_a_command():
    mods = _modules_after(
        "import sys\nfrom needlebend.cli import main\ntry:\n    main(['--version'])\nexcept SystemExit:\n    pass"
    )
    assert "numpy" not in mods and "click" not in mods, sorted(m for m in mods if "needlebend" in m or "click" in m)
    assert not any(m.startswith("needlebend.cli.") for m in mods)


def test_version_fast_path_says_what_click_says(capsys):
    """The answer given before click is imported is the one click's --version option gives."""
    from click.testing import CliRunner

    from needlebend.cli import cli, main

    with pytest.raises(SystemExit) as exc:
        main(["--version"])
    assert exc.value.code == 0
    fast = capsys.readouterr().out
    res = CliRunner().invoke(cli, ["--version"])
    assert res.exit_code == 0 and res.output == fast and fast.startswith("needlebend, version ")


def test_predict_loads_only_what_it_uses():
    mods = _modules_after(
        "from needlebend.cli import main\ntry:\n    main(['predict', '--gauge', '18', '--tip-load-n', '1.47', '--k0', '1500',"
        " '--k1', '1.5', '--json'])\nexcept SystemExit:\n    pass"
    )
    assert "needlebend.model.lumped" in mods
    assert _heavy(mods) == [] and "scipy" not in mods
    assert not {"needlebend.cli.imaging", "needlebend.cli.live", "needlebend.cli.experiments"} & mods


def _python_sources():
    for top in ("src", "tests", "benchmarks", "docs"):
        yield from (p for p in (ROOT / top).rglob("*.py") if p != Path(__file__).resolve())


def test_one_place_for_the_papers_needle_and_the_plot_backend():
    """PAPER_NEEDLE's numbers and matplotlib.use("Agg") are written once (model/needle.py, plotting.py)."""
    literal = re.compile(r"Needle\(\s*0\.20*\s*,\s*200e9\s*,\s*0\.635e-3\s*,\s*0\.5e-3\s*\)")
    needles, backends = [], []
    for path in _python_sources():
        for n, line in enumerate(path.read_text(encoding="utf-8").splitlines(), 1):
            where = f"{path.relative_to(ROOT)}:{n}"
            if literal.search(line) and ">>>" not in line:
                needles.append(where)
            if "matplotlib.use(" in line:
                backends.append(where)
    assert [w.split(":")[0] for w in needles] == ["src/needlebend/model/needle.py"], needles
    assert [b.split(":")[0] for b in backends] == ["src/needlebend/plotting.py"], backends


def test_version_names_the_lumped_model_kernel():
    """``--version`` says which kernel the lumped model runs on: python when told so, else numba if installed."""
    code = "import sys\nfrom needlebend.cli import main\ntry:\n    main(['--version'])\nexcept SystemExit:\n    pass"
    for wanted in ("python", None):
        env = {k: v for k, v in os.environ.items() if k != "NEEDLEBEND_KERNEL"}
        if wanted:
            env["NEEDLEBEND_KERNEL"] = wanted
        out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, check=True).stdout
        kernel = out.strip().rsplit("(lumped-model kernel: ", 1)[1].rstrip(")")
        if wanted:
            assert kernel == "python"
        else:  # numba is a declared dependency: installed, it is the kernel named
            import importlib.util

            assert kernel.startswith("numba") == (importlib.util.find_spec("numba") is not None)


def _frozen_writes(text: str) -> list[int]:
    """Lines of ``text`` (Python source) that write past a frozen dataclass: ``object.__setattr__`` / ``__delattr__``."""
    hits = {n for n, line in enumerate(text.splitlines(), 1) if re.search(r"object\s*\.\s*__(set|del)attr__", line)}
    for node in ast.walk(ast.parse(text)):
        f = node.func if isinstance(node, ast.Call) else None
        if isinstance(f, ast.Attribute) and f.attr in ("__setattr__", "__delattr__"):
            hits.add(node.lineno)  # also super().__setattr__, type(self).__setattr__, ...
        if isinstance(f, ast.Name) and f.id == "setattr" and node.args and isinstance(node.args[0], ast.Name) \
                and node.args[0].id == "self":
            hits.add(node.lineno)
    return sorted(hits)


def test_the_frozen_write_check_catches_each_form():
    src = "class A:\n    def __post_init__(self):\n        object.__setattr__(self, 'x', 1)\n"
    assert _frozen_writes(src) == [3]
    assert _frozen_writes("def f(m):\n    super(type(m), m).__setattr__('x', 1)\n") == [2]
    assert _frozen_writes("def f(self):\n    setattr(self, 'x', 1)\n") == [2]
    assert _frozen_writes("x = 1\n") == []


def test_no_frozen_dataclass_rewrites_itself():
    """Frozen dataclasses validate in __post_init__ and never write: values are made final where they are made."""
    found = [f"{p.relative_to(ROOT)}:{n}" for p in sorted((SRC / "needlebend").rglob("*.py"))
             for n in _frozen_writes(p.read_text(encoding="utf-8"))]
    assert found == [], found
