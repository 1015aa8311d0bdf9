"""Issue 34: what a newcomer types wrong, through the real scripts; what each script's
``--help`` offers; where reproduce.py writes by default.

Every user input error is one ``error: <field> ...`` line on stderr and exit status 2,
before any work starts. The cases run in one Python process per script that imports the
heavy modules once and forks a child per case: each child runs ``examples/<script>.py`` as
``__main__`` with its own ``sys.argv``, fresh Hydra state and a real exit status.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from torchrl_sosf.envs.doom import build_textmap, four_rooms_layout
from torchrl_sosf.envs.doom.scenario import build_wad_bytes

ROOT = Path(__file__).resolve().parents[2]

_HARNESS = r"""
import json, os, runpy, sys, tempfile, traceback
import hydra, torch, torchrl, torchrl_sosf.experiments.loop  # imported once, before the forks
results = []
for script, args in json.loads(sys.argv[1]):
    out, err = tempfile.TemporaryFile(), tempfile.TemporaryFile()
    pid = os.fork()
    if pid == 0:
        os.dup2(out.fileno(), 1)
        os.dup2(err.fileno(), 2)
        sys.argv = [script, *args]
        code = 0
        try:
            runpy.run_path(script, run_name="__main__")
        except SystemExit as e:
            code = e.code if isinstance(e.code, int) else (0 if e.code is None else 1)
        except BaseException:
            traceback.print_exc()
            code = 1
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(code)
    _, status = os.waitpid(pid, 0)
    out.seek(0)
    err.seek(0)
    results.append([os.waitstatus_to_exitcode(status), out.read().decode(), err.read().decode()])
print(json.dumps(results))
"""


def _run_cases(cases: list[tuple[str, list[str]]]) -> list[tuple[int, str, str]]:
    """``(exit status, stdout, stderr)`` of ``examples/<script> *args`` for each case."""
    runs = [[str(ROOT / "examples" / script), args] for script, args in cases]
    env = {k: v for k, v in os.environ.items() if k != "HYDRA_FULL_ERROR"}  # as a user runs it
    env.update(PYTHONWARNINGS="ignore", OMP_NUM_THREADS="1")
    proc = subprocess.run(
        [sys.executable, "-c", _HARNESS, json.dumps(runs)],
        capture_output=True,
        text=True,
        cwd=ROOT,
        env=env,
        timeout=600,
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    return [tuple(r) for r in json.loads(proc.stdout.strip().splitlines()[-1])]


def _wad(path: Path) -> Path:
    """A third-party-style map: the four-room geometry, one clip, no goal item of ours."""
    clip = (
        "thing { x = 400.0; y = 256.0; type = 2007; skill1 = true; skill2 = true; "
        "skill3 = true; skill4 = true; skill5 = true; single = true; }\n"
    )
    textmap = build_textmap(four_rooms_layout()) + "\n" + clip
    lumps = [("MAP01", b""), ("TEXTMAP", textmap.encode()), ("ENDMAP", b"")]
    path.write_bytes(build_wad_bytes(lumps))
    return path


# (script, overrides ({wad}, {text}, {tmp}: files of the test), what the error line starts
# with: the field, what it allows, the value)
BAD = [
    (
        "train_doom.py",
        "env.goal=variable:TREASURE",
        "error: env.goal must be 'exit', 'item' or 'variable:NAME' with NAME a ViZDoom "
        "GameVariable (e.g. variable:AMMO2, variable:HEALTH), got 'variable:TREASURE'",
    ),
    (
        "train_doom.py",
        "env.scenario={wad} env.goal=variable:AMMO2 env.map_name=MAP07",
        "error: env.map_name must be a map of {wad} (its maps: MAP01), got 'MAP07'",
    ),
    (
        "train_doom.py",
        "env.scenario={wad} env.goal=variable:AMMO2 env.agent_spawn=random",
        "error: env.agent_spawn must be 'map' or null for a .wad scenario without "
        "env.spawn_regions",
    ),
    (
        "train_doom.py",
        "env.scenario={text}",
        "error: env.scenario must be 'four_rooms' or the path of a WAD file, got '{text}': "
        "scenario is not a WAD file",
    ),
    (
        "train_doom.py",
        "env.scenario={tmp}/notes.txt",
        "error: env.scenario must be 'four_rooms' or the path of an existing .wad file (not a "
        ".wad file name)",
    ),
    (
        "train_doom.py",
        "env.scenario={tmp}/missing.wad",
        "error: env.scenario must be 'four_rooms' or the path of an existing .wad file (no such "
        "file), got '{tmp}/missing.wad'",
    ),
    ("train_doom.py", "env.x=1", "error: unknown key 'env.x' (the keys of env: "),
    (
        "train_doom.py",
        "env.scenaro={wad}",
        "error: unknown key 'env.scenaro': did you mean env.scenario? (the keys of env: ",
    ),
    ("train_doom.py", "env.goal_reward=delta", "error: env.goal_reward must be 'fixed' with"),
    ("train_doom.py", "preset=fast", "error: preset=fast: no such option of the group preset"),
    ("train.py", "preset=fast", "error: unknown key 'preset' (the top-level keys: "),
    # preset/ is a folder of examples/configs, but train_doom.yaml's group, not train.yaml's
    ("train.py", "preset=cpu", "error: unknown key 'preset' (the top-level keys: "),
    ("train.py", "model=lineer", "error: model=lineer: no such option of the group model"),
    (
        "train.py",
        "collector.num_workers=two",
        "error: collector.num_workers must be a positive integer, got 'two'",
    ),
    ("reproduce.py", "preset=cpu", "error: preset=cpu: no such option of the group preset"),
    ("reproduce.py", "seedz=[0]", "error: unknown key 'seedz': did you mean seeds?"),
]


@pytest.fixture(scope="module")
def outcomes(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("inputs")
    files = {"wad": str(_wad(tmp / "my_map.wad")), "text": str(tmp / "text.wad"), "tmp": str(tmp)}
    Path(files["text"]).write_text("not a map")
    (tmp / "notes.txt").write_text("not a map either")
    cases = [
        (script, [*args.format(**files).split(), f"hydra.run.dir={tmp}/hydra", "progress=false"])
        for script, args, _ in BAD
    ]
    return [
        (outcome, expected.format(**files))
        for outcome, (_, _, expected) in zip(_run_cases(cases), BAD)
    ]


@pytest.mark.parametrize("i", range(len(BAD)), ids=[f"{s}:{a}" for s, a, _ in BAD])
def test_a_user_input_error_is_one_line_naming_the_field(outcomes, i):
    if "variable:TREASURE" in BAD[i][1]:  # the game variables are vizdoom's
        pytest.importorskip("vizdoom", reason="needs the doom extra")
    (code, _, stderr), expected = outcomes[i]
    lines = stderr.strip().splitlines()
    assert code == 2, stderr[-3000:]
    assert len(lines) == 1 and lines[0].startswith(expected), stderr[-3000:]


def test_each_scripts_help_lists_only_the_groups_it_accepts():
    helps = _run_cases(
        [(script, ["--help"]) for script in ("train.py", "train_doom.py", "reproduce.py")]
    )
    groups = {}
    for script, (code, stdout, stderr) in zip(("train", "train_doom", "reproduce"), helps):
        assert code == 0, stderr[-3000:]
        block = stdout.split("== Configuration groups ==")[1].split("== Config ==")[0]
        lines = [line for line in block.splitlines()[1:] if ": " in line]  # "group: options"
        groups[script] = {line.split(": ")[0]: line.split(": ")[1] for line in lines}
    # each script's own groups (cli.config_groups_help): not train_doom.yaml's preset/ for
    # train.py (which refuses preset=... in one line, BAD: "unknown key 'preset'"), and
    # no schema node as an option
    assert sorted(groups["train"]) == ["env", "loss", "model"]
    assert groups["train"]["env"] == "axes, doom, reacher"
    assert groups["train"]["loss"] == "paper, sf_dqn"  # config.LOSS_SETUPS
    assert sorted(groups["train_doom"]) == ["env", "model", "preset"]
    assert groups["train_doom"]["preset"] == "cpu, paper"  # examples/configs/preset/*.yaml
    assert groups["reproduce"] == {"preset": "fast, full, reacher, reacher_fast, reacher_paper"}


def test_reproduce_writes_under_runs_unless_told_otherwise():
    """The committed results (docs/results/) are rewritten only by an explicit output_dir."""
    from hydra import compose, initialize_config_dir
    from hydra.core.config_store import ConfigStore

    from torchrl_sosf.paper.reproduce import ReproduceConfig

    assert ReproduceConfig().output_dir.startswith("runs/")
    ConfigStore.instance().store(name="reproduce_schema", node=ReproduceConfig)
    configs = ROOT / "examples" / "paper_configs" / "reproduce"
    presets = sorted(p.stem for p in (configs / "preset").glob("*.yaml"))
    assert "full" in presets and "reacher" in presets
    with initialize_config_dir(str(configs), version_base="1.3"):
        for preset in [None, *presets]:
            cfg = compose("config", overrides=[] if preset is None else [f"preset={preset}"])
            assert cfg.output_dir.startswith("runs/"), (preset, cfg.output_dir)
        explicit = compose("config", overrides=["output_dir=docs/results/axes"])
        assert explicit.output_dir == "docs/results/axes"
