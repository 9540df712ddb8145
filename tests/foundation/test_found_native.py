"""Where compiled kernels go (mrobot_common.native.build_dir) and the one build CLI."""
from pathlib import Path

from mrobot_common import native
from host.planner import native as planner_native
from host.localizer import gn_native


def test_env_folder_wins(monkeypatch, tmp_path):
    monkeypatch.setenv("MROBOT_NATIVE_DIR", str(tmp_path / "k"))
    assert native.build_dir() == tmp_path / "k"
    assert planner_native.library_path().parent == tmp_path / "k"
    assert gn_native.library_path().parent == tmp_path / "k"


def test_unwritable_package_folder_falls_back_to_the_user_cache(monkeypatch, tmp_path):
    blocker = tmp_path / "site"
    blocker.write_text("a file where the build folder's parent would be")
    monkeypatch.delenv("MROBOT_NATIVE_DIR", raising=False)
    monkeypatch.setattr(native, "DEFAULT_DIR", blocker / "build" / "native")
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache"))
    assert native.build_dir() == tmp_path / "cache" / "mrobot" / "native"
    monkeypatch.setattr(native, "DEFAULT_DIR", tmp_path / "repo" / "build" / "native")
    assert native.build_dir() == tmp_path / "repo" / "build" / "native"   # creatable


def test_build_cli_builds_into_the_chosen_folder(monkeypatch, tmp_path, capsys):
    monkeypatch.setenv("MROBOT_NATIVE_DIR", str(tmp_path))
    assert planner_native.main([]) == 1
    assert "not built" in capsys.readouterr().err and list(tmp_path.iterdir()) == []
    assert planner_native.main(["--build"]) == 0
    lib = planner_native.library_path()
    assert lib.exists() and str(lib) in capsys.readouterr().out
    assert Path(lib).parent == tmp_path
