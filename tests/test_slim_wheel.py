"""benchmarks/slim_wheel.py: the GPU carry's slim wheel keeps every other file and a RECORD pip accepts."""

import zipfile

import pytest

import benchmark_scripts


def _module():
    return benchmark_scripts.load("slim_wheel")


def test_the_slim_wheel_drops_the_viewer_and_its_record_lines_only(tmp_path):
    slim = _module()
    members = {"mujoco/__init__.py": b"x = 1\n", "mujoco/experimental/studio/a.so": b"\0" * 100,
               "mujoco/_render_filament.so": b"\1" * 10, "mujoco/libmujoco.so": b"\2" * 50}
    record = "".join(f"{name},sha256=abc,{len(data)}\n" for name, data in members.items())
    record += "mujoco-3.17.0.dist-info/RECORD,,\n"
    full = tmp_path / "full" / "mujoco-3.17.0-py3-none-any.whl"
    full.parent.mkdir()
    with zipfile.ZipFile(full, "w") as z:
        for name, data in members.items():
            z.writestr(name, data)
        z.writestr("mujoco-3.17.0.dist-info/RECORD", record)
    (tmp_path / "slim").mkdir()
    out = slim.slim(full, tmp_path / "slim", slim.DROP)
    with zipfile.ZipFile(out) as z:
        assert sorted(z.namelist()) == ["mujoco-3.17.0.dist-info/RECORD", "mujoco/__init__.py", "mujoco/libmujoco.so"]
        assert z.read("mujoco/libmujoco.so") == members["mujoco/libmujoco.so"]
        lines = z.read("mujoco-3.17.0.dist-info/RECORD").decode().splitlines()
    assert [line.split(",")[0] for line in lines] == ["mujoco/__init__.py", "mujoco/libmujoco.so",
                                                      "mujoco-3.17.0.dist-info/RECORD"]
    with pytest.raises(SystemExit, match="another directory"):
        slim.slim(full, full.parent, slim.DROP)
