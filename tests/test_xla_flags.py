"""_xla_flags.py: the MJX CPU flags are added without clobbering what the user set."""

from a3_jax import _xla_flags


def test_flags_added_to_empty_and_kept_when_user_set_them():
    assert _xla_flags.with_cpu_flags("") == " ".join(_xla_flags.CPU_FLAGS)
    mine = "--xla_cpu_use_fusion_emitters=true --xla_force_host_platform_device_count=4"
    out = _xla_flags.with_cpu_flags(mine)
    assert "--xla_cpu_use_fusion_emitters=true" in out and "--xla_cpu_use_fusion_emitters=false" not in out
    assert "--xla_force_host_platform_device_count=4" in out
    assert "--xla_cpu_enable_concurrency_optimized_scheduler=false" in out
    assert _xla_flags.with_cpu_flags(out) == out  # idempotent


def test_import_sets_them(monkeypatch):
    monkeypatch.setenv("XLA_FLAGS", "--xla_dump_to=/tmp/x")
    _xla_flags.set_cpu_flags()
    import os
    flags = os.environ["XLA_FLAGS"]
    assert flags.startswith("--xla_dump_to=/tmp/x") and all(f in flags for f in _xla_flags.CPU_FLAGS)


def test_only_jaxlib_0_10_gets_them():
    assert _xla_flags.needs_cpu_flags("0.10.2")
    assert not _xla_flags.needs_cpu_flags("0.11.2")  # aborts on the unknown fusion-emitter flag
    assert not _xla_flags.needs_cpu_flags("0.9.0")
