"""The README runs as written: its example session, command by command,
against the test server (the ids each command prints substituted into the
later ones, as a user would), and its Python snippet.

The session's aliases name cargo packages; the test runs the binaries
``cargo build --workspace --bins`` made of them (``target/debug``), so it
checks the commands and their order, not cargo itself.
"""

from __future__ import annotations

import os
import re
import shlex
import subprocess
import sys
from pathlib import Path

from support import REPO

README = REPO / "README.md"

# The binary each package's alias runs.
BINARIES = {"cairn-client": "cairn", "cairn-sim": "cairn-sim"}


def section(title: str) -> str:
    text = README.read_text()
    start = text.index(f"## {title}\n")
    end = text.find("\n## ", start + 1)
    return text[start : end if end >= 0 else len(text)]


def block(text: str, lang: str) -> str:
    """The first fenced block of ``lang`` in ``text``."""
    m = re.search(rf"```{lang}\n(.*?)```", text, re.S)
    assert m, f"no ```{lang} block"
    return m.group(1)


def commands(script: str) -> tuple[dict[str, list[str]], list[list[str]]]:
    """The aliases (name -> the binary they run) and the commands, in order;
    comments and blank lines dropped."""
    aliases: dict[str, list[str]] = {}
    out: list[list[str]] = []
    for line in script.splitlines():
        line = re.sub(r"\s{2,}#.*$", "", line).strip()
        if not line or line.startswith("#"):
            continue
        words = shlex.split(line)
        if words[0] == "alias":
            name, _, value = words[1].partition("=")
            target = shlex.split(value)
            assert target[:2] == ["cargo", "run"] and "-p" in target, f"alias {name}: {value}"
            package = target[target.index("-p") + 1]
            assert package in BINARIES, f"alias {name} runs package {package}"
            binary = REPO / "target" / "debug" / BINARIES[package]
            assert binary.is_file(), f"{binary} is missing: cargo build --workspace --bins"
            aliases[name] = [str(binary)]
            continue
        out.append(words)
    return aliases, out


def test_the_example_session_runs_as_written(server, tmp_path) -> None:
    aliases, cmds = commands(block(section("An example session"), "sh"))
    assert len(cmds) >= 15, cmds
    (tmp_path / "data").symlink_to(REPO / "data")
    env = {k: v for k, v in os.environ.items() if not k.startswith("CAIRN_")}
    env["CAIRN_SERVER"] = f"http://{server.address}"
    ids: dict[str, str] = {}
    outputs: list[tuple[list[str], str]] = []
    for words in cmds:
        if words[0] == "python3":
            words = [sys.executable, *words[1:]]
        elif words[0] in aliases:
            words = [*aliases[words[0]], *words[1:]]
        for k, v in ids.items():
            words = [w.replace(k, v) for w in words]
        left = [w for w in words if any(p in w for p in ("SITE_ID", "STONE_ID", "PLAN_ID", "X,Y,Z"))]
        assert not left, f"{words}: no id printed yet for {left}"
        r = subprocess.run(words, cwd=tmp_path, env=env, capture_output=True, text=True, timeout=600)
        assert r.returncode == 0, f"{shlex.join(words)} failed ({r.returncode}):\n{r.stdout}\n{r.stderr}"
        out = r.stdout
        outputs.append((words, out))
        if (m := re.search(r"^site (site-\S+)", out, re.M)) and "SITE_ID" not in ids:
            ids["SITE_ID"] = m.group(1)
        if (m := re.search(r"^stone (stone-\S+)", out, re.M)) and "STONE_ID" not in ids:
            ids["STONE_ID"] = m.group(1)
        if m := re.search(r"--sensor (\S+)", out):
            ids["X,Y,Z"] = m.group(1)
        if m := re.search(r"^plan (plan-\S+) for stone", out, re.M):
            ids["PLAN_ID"] = m.group(1)

    def output_of(*words: str) -> list[str]:
        found = [out for cmd, out in outputs if all(w in cmd for w in words)]
        assert found, f"the session has no command with {words}"
        return found

    # Something to build: the target is out of reach and the path says why.
    (path,) = output_of("path")
    assert re.search(r"^not reachable: \S", path, re.M), path
    # A gap to fill, which the reported placement makes smaller.
    gaps = [float(re.search(r"gap volume\s+([0-9.]+) cm\^3", o).group(1)) for o in output_of("mars")]
    assert len(gaps) >= 2 and gaps[0] > 0 and "empty" not in output_of("mars")[0], gaps
    assert gaps[-1] < gaps[0], gaps
    # A plan with ranked poses, and a placement that made version 2.
    (plan,) = output_of("plan")
    assert re.search(r"^\s+#1\s+rest \(", plan, re.M), plan
    (report,) = output_of("placement", "report")
    assert "PLACED" in report and "structure v2" in report, report
    (shown,) = output_of("structure", "show")
    assert "version 2" in shown, shown
    # Both stones registered (one from the mesh, one from the scan).
    (stones,) = output_of("stone", "list")
    assert "2 stone(s)" in stones, stones
    for png in ("path.png", "gap.png", "plan.png", "stones.png"):
        assert (tmp_path / png).stat().st_size > 1000, png


def test_the_python_snippet_runs_as_written(server) -> None:
    code = block(section("Python"), "python")
    assert "127.0.0.1:50051" in code
    code = code.replace("127.0.0.1:50051", server.address)
    r = subprocess.run([sys.executable, "-c", code], cwd=REPO, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, f"the README's Python snippet failed:\n{r.stdout}\n{r.stderr}"
    assert "nope" in r.stdout, r.stdout
