"""requirements.lock pins every package `make` installs, and is regenerated with pyproject.toml."""

from __future__ import annotations

from corri2p import lockfile


def test_lock_is_current_and_installed():
    problems = lockfile.check()
    assert not problems, "\n".join(problems)


def test_a_changed_dependency_makes_the_lock_stale(tmp_path):
    text = (lockfile.ROOT / "pyproject.toml").read_text()
    changed = tmp_path / "pyproject.toml"
    changed.write_text(text.replace('"tqdm>=4.65",', '"tqdm>=4.66",'))
    assert lockfile.inputs_hash(changed) != lockfile.inputs_hash()
    reformatted = tmp_path / "same.toml"
    reformatted.write_text("# a comment\n" + text)
    assert lockfile.inputs_hash(reformatted) == lockfile.inputs_hash()


def test_every_pin_is_exact():
    inputs, pins = lockfile.read_lock()
    assert inputs and len(pins) > 50
    text = (lockfile.ROOT / lockfile.LOCK).read_text().splitlines()
    body = [ln for ln in text if ln and not ln.startswith("#")]
    assert len(body) == len(pins), "every line of the lock is name==version"
    for name in ("torch", "numpy", "open3d", "nuscenes-devkit", "scipy", "pandas", "pip"):
        assert name in pins
