"""numba's cache is cleared when any source of the package changes (not only the cached
function's own file)."""

from __future__ import annotations

from pathlib import Path

from segway_mj import _cache


def test_a_changed_source_clears_every_cached_function(tmp_path: Path) -> None:
    pkg = tmp_path / "pkg"
    (pkg / "sub" / "__pycache__").mkdir(parents=True)
    (pkg / "a.py").write_text("x = 1\n")
    (pkg / "sub" / "b.py").write_text("y = 2\n")
    stamp = pkg / "__pycache__" / "stamp"
    cached = pkg / "sub" / "__pycache__" / "b.f-1.py311.nbi"
    cached.write_text("index")
    assert _cache.refresh(pkg, stamp) is True  # no stamp yet: whatever is cached may be stale
    assert not cached.exists() and stamp.exists()
    cached.write_text("index")  # compiled again from these sources
    assert _cache.refresh(pkg, stamp) is False
    assert cached.exists()
    (pkg / "a.py").write_text("x = 3\n")  # another file than the cached function's
    assert _cache.refresh(pkg, stamp) is True
    assert not cached.exists()


def test_the_package_stamp_matches_its_sources() -> None:
    """Importing segway_mj left the stamp of the sources it runs."""
    assert _cache.STAMP.read_text(encoding="ascii") == _cache.sources_digest()


def test_the_digest_names_the_engine_release(monkeypatch, tmp_path: Path) -> None:
    """Another MuJoCo (its mjtState bits, its library) invalidates the compiled code too."""
    (tmp_path / "a.py").write_text("x = 1\n")
    before = _cache.sources_digest(tmp_path)
    real = _cache.metadata.version
    monkeypatch.setattr(_cache.metadata, "version", lambda d: "9.9.9" if d == "mujoco" else real(d))
    assert _cache.sources_digest(tmp_path) != before


def test_the_first_run_after_an_install_says_it_compiles_then_never_again(
    monkeypatch, tmp_path: Path, capsys
) -> None:
    from segway_mj.cli import main

    monkeypatch.setattr(_cache, "COMPILED", tmp_path / "compiled")  # as after an install
    argv = ["run", "paper-fig2", "--no-log", "--set", "duration_s=0.1"]
    assert main(argv) == 1  # too short to settle
    err = capsys.readouterr().err.splitlines()
    assert err[0].startswith("segway-mj: compiling the laws for this machine (once after")
    assert len(err) == 2 and err[1].startswith("segway-mj: compiled in ") and err[1][-2:] == " s"
    assert _cache.compiled()
    assert main(argv) == 1
    assert capsys.readouterr().err == ""
    (tmp_path / "compiled").unlink()
    assert main(["check", "paper-fig2", "paper-fig3", "--set", "duration_s=0.1"]) == 1
    notice = [x for x in capsys.readouterr().err.splitlines() if "compil" in x]
    assert len(notice) == 2 and notice[1].startswith("segway-mj: compiled in ")  # once each
    assert main(["run", "nope"]) == 2  # a refusal is not a run: nothing about compiling
    (tmp_path / "compiled").unlink()
    assert main(["run", "nope"]) == 2
    assert "compil" not in capsys.readouterr().err
