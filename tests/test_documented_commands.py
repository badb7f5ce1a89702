"""The commands shown in README.md and docs/ are the CLI's contract: each one parses, and each one
that needs no downloaded weights runs end to end in a tiny setting."""

from __future__ import annotations

import re
import shlex
import time
from pathlib import Path

import numpy as np
import pytest

from hindex_repr.cli import APP as REPR_APP
from hindex_rl.cli import APP as RL_APP

REPO = Path(__file__).resolve().parents[1]
APPS = {"hindex-rl": RL_APP, "hindex-repr": REPR_APP}


def documented_commands() -> list[tuple[str, list[str]]]:
    """(where, argv with the program first) for every hindex command in a bash block of the docs."""
    out = []
    for md in [REPO / "README.md", *sorted((REPO / "docs").glob("*.md"))]:
        out += commands_in(md.read_text(), md.name)
    return out


def commands_in(text: str, name: str) -> list[tuple[str, list[str]]]:
    """``documented_commands`` for one markdown text called ``name``."""
    out = []
    for block in re.findall(r"```bash\n(.*?)```", text, flags=re.S):
        # a command continued over lines with a trailing backslash is one command: all its flags are checked
        for line in re.sub(r"\s*\\\n\s*", " ", block).splitlines():
            for part in line.split("&&"):
                words = shlex.split(part.split(" #")[0], comments=False)
                words = [w.removeprefix(".venv/bin/") for w in words]
                if words and words[0] in APPS:
                    out.append((f"{name}: {part.strip()}", words))
    return out


COMMANDS = documented_commands()


def test_the_docs_show_commands_of_both_clis() -> None:
    progs = {argv[0] for _, argv in COMMANDS}
    assert progs == {"hindex-rl", "hindex-repr"} and len(COMMANDS) >= 20


def test_a_command_continued_over_lines_is_read_whole() -> None:
    text = (
        "```bash\npython bench.py --a \\\n    --b 1\n"
        "hindex-rl train --task door \\\n  --seed 3 && hindex-rl ls runs\n```\n"
    )
    assert commands_in(text, "x.md") == [
        ("x.md: hindex-rl train --task door --seed 3", ["hindex-rl", "train", "--task", "door", "--seed", "3"]),
        ("x.md: hindex-rl ls runs", ["hindex-rl", "ls", "runs"]),
    ]


@pytest.mark.parametrize(("where", "argv"), COMMANDS, ids=[w for w, _ in COMMANDS])
def test_documented_command_parses(where, argv) -> None:
    verb, args = APPS[argv[0]].parse(argv[1:])  # raises SystemExit on any unknown flag or value
    assert verb.name and args is not None


# Tiny overrides per verb (later flags win), and which documented commands can run here: those
# that need no official weights.
TINY = {
    "train": [
        "--iterations",
        "1",
        "--trajectories",
        "2",
        "--horizon",
        "6",
        "--eval-episodes",
        "1",
        "--num-demos",
        "1",
        "--demo-steps",
        "6",
    ],
    "bc": ["--horizon", "6", "--eval-episodes", "1", "--num-demos", "1", "--demo-steps", "6"],
    "demos render": ["--episodes", "1", "--size", "32"],
    "demos generate": ["--episodes", "1"],
    "eval": ["--episodes", "1"],
    "adapt": ["--iters", "1", "--batch-size", "1", "--perceptual", "pixel", "--weights", "random"],
    "sweep": [
        "--seeds",
        "0",
        "--demos",
        "expert",
        "--num-demos",
        "1",
        "--horizon",
        "6",
        "--demo-steps",
        "6",
        "--eval-episodes",
        "1",
        "--iterations",
        "1",
        "--trajectories",
        "2",
        "--no-estimate",  # the probe has its own test (test_simcheck.py); here it would only add time
    ],
}


def _runnable(verb: str, argv: list[str]) -> str | None:
    """None if the command can run offline here, else why not."""
    joined = " ".join(argv)
    if verb in ("convert", "adapter from-checkpoint", "adapter push", "assets dexmv"):
        return "needs upstream checkpoint files or the network"
    if "encoder:" in joined and "--weights random" not in joined:
        return "needs the encoder's official weights"
    if verb == "embed" and "--weights random" not in joined:
        return "needs the encoder's official weights"
    if verb == "verify":
        return "compares pretrained encoders' runs with the published numbers (tests/test_verify.py runs it)"
    if "--sim warp" in joined:
        return "compiles MuJoCo Warp's kernels (minutes): tests/test_warp.py runs it in the slow tier"
    if verb == "sweep" and ("--backend ray" in joined or "mypkg" in joined):
        return "needs a Ray cluster's shared storage or the user's own package"
    return None


def test_documented_commands_run_in_a_tiny_setting(shared_data, rendering, tmp_path, monkeypatch) -> None:
    """Run, in documentation order, every command that needs no downloaded weights."""
    from PIL import Image

    monkeypatch.chdir(tmp_path)
    (tmp_path / "frames").mkdir()
    for i in range(2):
        Image.fromarray(np.full((40, 40, 3), 60 * i, np.uint8)).save(tmp_path / "frames" / f"{i}.png")
    ran, skipped = [], []
    for where, argv in COMMANDS:
        app = APPS[argv[0]]
        verb, rest = app.find(argv[1:])
        words = [str(p) for w in rest for p in (sorted(tmp_path.glob(w)) if "*" in w else [w])]
        if verb.name == "eval" and not (tmp_path / words[words.index("--ckpt") + 1]).is_dir():
            skipped.append((where, "its run comes from a command that needs weights"))
            continue
        if verb.name == "report" and not (tmp_path / words[0]).is_dir():
            skipped.append((where, "its sweep comes from a command that did not run here"))
            continue
        why = _runnable(verb.name, argv)
        if why:
            skipped.append((where, why))
            continue
        extra = TINY.get(verb.name, [])
        if verb.name in ("train", "bc", "adapt") and "--resume" not in words:
            extra = [*extra, "--overwrite"]
        t0 = time.perf_counter()
        rc = app.main([*verb.name.split(), *words, *extra])
        assert rc == 0, where
        ran.append((where, round(time.perf_counter() - t0, 1)))
    assert len(ran) >= 8, (ran, skipped)


def test_the_docs_task_table_is_the_registry(capsys) -> None:
    text = (REPO / "docs" / "envs.md").read_text()
    documented = re.search(r"<!-- tasks-table -->\n```text\n(.*?)```", text, flags=re.S)
    assert documented, "docs/envs.md lost its task table"
    assert RL_APP.main(["tasks"]) == 0
    assert documented.group(1) == capsys.readouterr().out
