"""A small mutation run over the pure core: does a one-line bug fail a test?

Each mutant changes one operator or name in one module (a sign, a comparison, min/max, q for
q_d, a dropped transpose, a swapped Jacobian frame), in a copy of the tree; the pure tests (no
ROS processes) run against it with -x. A mutant that passes every test "survives": either a
behaviour no test pins down, or an equivalent mutant (listed, to be judged by a reader).

    python scripts/mutate.py                 # a seeded sample (see --limit), ~15 min on 2 cores
    python scripts/mutate.py --limit 0       # every mutant
    python scripts/mutate.py --module motion_control/core/laws/pd_plus.py
"""

from __future__ import annotations

import argparse
import ast
import copy
import random
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
TARGETS = [*sorted((ROOT / "motion_control/core/laws").glob("*.py")),
           *(ROOT / "motion_control/core" / f for f in (
               "gains.py", "loop.py", "trajectory.py", "task_trajectory.py", "orientation.py",
               "task_space.py", "guard.py", "controller.py"))]
PURE_TESTS = ["test/test_controller_core.py", "test/test_pendulum.py",
              "test/test_gains_and_loop.py", "test/test_trajectory.py",
              "test/test_task_trajectory.py", "test/test_task_space.py", "test/test_task_laws.py",
              "test/test_safety.py", "test/test_method1.py", "test/test_model.py",
              "test/test_closed_loop.py"]
BINOP = {ast.Add: ast.Sub, ast.Sub: ast.Add}
CMP = {ast.Lt: ast.LtE, ast.LtE: ast.Lt, ast.Gt: ast.GtE, ast.GtE: ast.Gt, ast.Eq: ast.NotEq,
       ast.NotEq: ast.Eq}
NAMES = {"q_d": "q", "v_d": "v", "q": "q_d", "v": "v_d", "T_d": "T", "min": "max", "max": "min",
         "LWA": "LOCAL", "LOCAL": "LWA"}


def _skip(node: ast.AST, parents: dict[ast.AST, ast.AST]) -> bool:
    """Inside an f-string, a docstring, a __repr__ or a raise: messages, not behaviour."""
    while node in parents:
        node = parents[node]
        if isinstance(node, ast.JoinedStr | ast.Raise):
            return True
        if isinstance(node, ast.FunctionDef) and node.name in ("__repr__", "describe"):
            return True
    return False


def mutants(path: Path):
    """(line, description, new source) for every mutant of ``path``."""
    tree = ast.parse(path.read_text())
    parents = {c: p for p in ast.walk(tree) for c in ast.iter_child_nodes(p)}
    sites = []
    for node in ast.walk(tree):
        if _skip(node, parents):
            continue
        if isinstance(node, ast.BinOp | ast.AugAssign) and type(node.op) in BINOP:
            sites.append((node, "op", f"{type(node.op).__name__} -> "
                                      f"{BINOP[type(node.op)].__name__}"))
        elif isinstance(node, ast.Compare) and len(node.ops) == 1 and type(node.ops[0]) in CMP:
            sites.append((node, "cmp", f"{type(node.ops[0]).__name__} -> "
                                       f"{CMP[type(node.ops[0])].__name__}"))
        elif isinstance(node, ast.Name) and node.id in NAMES and isinstance(node.ctx, ast.Load):
            sites.append((node, "name", f"{node.id} -> {NAMES[node.id]}"))
        elif isinstance(node, ast.Attribute) and node.attr == "T":
            sites.append((node, "transpose", "X.T -> X"))
        elif isinstance(node, ast.UnaryOp) and isinstance(node.op, ast.USub):
            sites.append((node, "neg", "-x -> x"))
    for index, (node, kind, what) in enumerate(sites):
        mutated = copy.deepcopy(tree)
        target = [n for n in ast.walk(mutated)][[n for n in ast.walk(tree)].index(node)]
        if kind == "op":
            target.op = BINOP[type(target.op)]()
        elif kind == "cmp":
            target.ops = [CMP[type(target.ops[0])]()]
        elif kind == "name":
            target.id = NAMES[target.id]
        else:
            parent = [n for n in ast.walk(mutated)][[n for n in ast.walk(tree)].index(
                parents[node])]
            replacement = target.value if kind == "transpose" else target.operand
            for field, value in ast.iter_fields(parent):
                if value is target:
                    setattr(parent, field, replacement)
                elif isinstance(value, list) and target in value:
                    value[value.index(target)] = replacement
        yield node.lineno, f"{what} (site {index})", ast.unparse(mutated)


def run(limit: int, seed: int, modules: list[Path], timeout: float) -> int:
    every = [(m, line, what, src) for m in modules for line, what, src in mutants(m)]
    chosen = every if limit <= 0 or limit >= len(every) else \
        sorted(random.Random(seed).sample(every, limit), key=lambda x: (str(x[0]), x[1]))
    print(f"{len(every)} mutants in {len(modules)} modules; running {len(chosen)}", flush=True)
    killed, survived, t0 = 0, [], time.monotonic()
    with tempfile.TemporaryDirectory(prefix="mutate_") as tmp:
        work = Path(tmp) / "tree"
        shutil.copytree(ROOT, work, ignore=shutil.ignore_patterns(".venv", ".git", "out",
                                                                   "*.egg-info"))
        env = {**__import__("os").environ, "PYTHONPATH": str(work)}
        for module, line, what, src in chosen:
            rel = module.relative_to(ROOT)
            original = (work / rel).read_text()
            (work / rel).write_text(src)
            try:
                r = subprocess.run([sys.executable, "-m", "pytest", "-x", "-q", "-p",
                                    "no:cacheprovider", *PURE_TESTS], cwd=work, env=env,
                                   capture_output=True, text=True, timeout=timeout)
                dead = r.returncode != 0
            except subprocess.TimeoutExpired:
                dead = True  # a hang is a failure a test shows
            finally:
                (work / rel).write_text(original)
            killed += dead
            if not dead:
                survived.append(f"{rel}:{line}: {what}")
            print(f"{'killed  ' if dead else 'SURVIVED'} {rel}:{line} {what}", flush=True)
    n = len(chosen)
    print(f"\nkill rate {killed}/{n} = {100 * killed / max(n, 1):.1f} % in "
          f"{time.monotonic() - t0:.0f} s; survivors:")
    for s in survived:
        print("  " + s)
    return 0


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--limit", type=int, default=120, help="mutants to run (0: all)")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--module", action="append", type=Path, help="only these modules")
    ap.add_argument("--timeout", type=float, default=300.0, help="s per mutant")
    a = ap.parse_args(argv)
    modules = [m.resolve() for m in a.module] if a.module else TARGETS
    return run(a.limit, a.seed, modules, a.timeout)


if __name__ == "__main__":
    raise SystemExit(main())
