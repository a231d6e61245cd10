"""Track names: built-in tracks, users' maps by name (--maps-dir, $F1TENTH_MJ_MAPS), and the help's examples."""

import ast
import re
import runpy
import shlex
import shutil

import pytest
from conftest import REAL_MAPS, REPO

from f1tenth_mj import assets
from f1tenth_mj.assets import MAPS_ENV, TRACKS_DIR, resolve_map, track_argument
from f1tenth_mj.cli_errors import existing_folder


@pytest.fixture
def maps(tmp_path, monkeypatch):
    """A maps folder holding the built-in oval_small as `myoval/myoval_map.yaml` and `other/other.yaml`."""
    monkeypatch.delenv(MAPS_ENV, raising=False)
    for name, file in (("myoval", "myoval_map.yaml"), ("other", "other.yaml")):
        (tmp_path / name).mkdir()
        shutil.copy(TRACKS_DIR / "oval_small" / "map.png", tmp_path / name / "map.png")
        shutil.copy(TRACKS_DIR / "oval_small" / "map.yaml", tmp_path / name / file)
    return tmp_path


def test_a_maps_folder_names_its_maps_in_both_conventions(maps):
    assert resolve_map("myoval", maps) == maps / "myoval" / "myoval_map.yaml"
    assert resolve_map("other", maps) == maps / "other" / "other.yaml"
    assert resolve_map("oval_small", maps) == TRACKS_DIR / "oval_small" / "map.yaml"


def test_the_environment_names_maps_folders(maps, tmp_path_factory, monkeypatch):
    empty = tmp_path_factory.mktemp("empty")
    monkeypatch.setenv(MAPS_ENV, f"{empty}:{maps}")
    assert resolve_map("myoval") == maps / "myoval" / "myoval_map.yaml"
    # --maps-dir comes first: a map of the same name there wins.
    (empty / "myoval").mkdir()
    (empty / "myoval" / "myoval.yaml").write_text("image: map.png\n")
    assert resolve_map("myoval", empty) == empty / "myoval" / "myoval.yaml"


def test_an_unknown_name_says_where_it_was_looked_for(maps, monkeypatch):
    monkeypatch.setenv(MAPS_ENV, str(maps / "gone"))
    with pytest.raises(ValueError, match=r"unknown track 'nowhere'.*oval_small.*searched: .*gone \(no such folder\)"):
        resolve_map("nowhere", maps)
    with pytest.raises(ValueError, match="--maps-dir"):
        monkeypatch.delenv(MAPS_ENV)
        resolve_map("nowhere")
    # A name is a folder of the maps folder, never a path out of it.
    with pytest.raises(ValueError, match="unknown track"):
        resolve_map("../myoval", maps / "other")


def test_runs_record_a_users_map_by_its_yaml(maps):
    assert track_argument("myoval", maps) == str(maps / "myoval" / "myoval_map.yaml")
    assert track_argument("oval_small", maps) == "oval_small"
    assert track_argument("some/where.yaml", maps) == "some/where.yaml"
    assert existing_folder(str(maps)) == maps


def test_scripts_take_a_map_by_name(maps, tmp_path_factory, capsys):
    evaluate = runpy.run_path(str(REPO / "scripts" / "evaluate.py"))
    sim2real = runpy.run_path(str(REPO / "scripts" / "sim2real.py"))
    out = tmp_path_factory.mktemp("out")
    args = evaluate["parse_args"](["pure_pursuit", "--maps-dir", str(maps), "--track", "myoval", "--out", f"{out}/e"])
    assert args.track == str(maps / "myoval" / "myoval_map.yaml")
    args = sim2real["parse_args"](["--track", "other", "--maps-dir", str(maps), "--out", str(out / "s")])
    assert args.track == str(maps / "other" / "other.yaml")
    train = runpy.run_path(str(REPO / "scripts" / "train.py"))
    _, [(config, _)] = train["parse_args"](["--track", "myoval", "--maps-dir", str(maps), "--out", f"{out}/t"])
    assert config.env.track == str(maps / "myoval" / "myoval_map.yaml")
    with pytest.raises(SystemExit) as exit_:
        evaluate["parse_args"](["pure_pursuit", "--maps-dir", f"{maps}/gone", "--track", "x", "--out", f"{out}/e"])
    assert exit_.value.code == 2
    assert "--maps-dir: no such folder" in capsys.readouterr().err
    assert not (out / "e").exists()


def _help_examples():
    """(script, track, maps folder) of every `--track` in the scripts' usage examples."""
    for script in sorted((REPO / "scripts").glob("*.py")):
        for line in (ast.get_docstring(ast.parse(script.read_text())) or "").splitlines():
            if line.strip().startswith("python scripts/") and "--track" in line:
                words = [w.strip("[]") for w in shlex.split(line.split("#")[0])]
                flags = {w: v for w, v in zip(words, words[1:]) if w.startswith("--")}
                yield script.name, flags["--track"], flags.get("--maps-dir")


@pytest.mark.parametrize("script, track, maps_dir", list(_help_examples()))
def test_the_help_examples_name_tracks_that_exist(script, track, maps_dir, shared_maps, monkeypatch):
    monkeypatch.delenv(MAPS_ENV, raising=False)
    monkeypatch.chdir(REPO)  # the examples run from the checkout's root
    if re.fullmatch(r"\.\.\.|[A-Z_]+", track):
        pytest.skip(f"{track!r} is a placeholder")
    assert resolve_map(track, maps_dir).is_file()


def test_the_real_database_maps_resolve_by_name(shared_maps):
    for name, yaml in REAL_MAPS.items():
        assert resolve_map(name, shared_maps).resolve() == yaml.resolve()
    assert assets.builtin_tracks()
