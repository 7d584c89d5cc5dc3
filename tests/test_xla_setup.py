"""The XLA option jaxfc sets on import (jaxfc.xla_setup)."""

import pytest

from jaxfc import xla_setup

ENTRY = f"{xla_setup.OPTION}={xla_setup.BYTES}"


def test_option_is_added_to_xla_flags():
    assert xla_setup.with_option("") == f"--xla_backend_extra_options={ENTRY}"
    flags = "--xla_force_host_platform_device_count=2"
    assert xla_setup.with_option(flags) == f"{flags} --xla_backend_extra_options={ENTRY}"


def test_other_backend_options_are_kept_in_the_same_flag():
    flags = "--xla_backend_extra_options=a=1 --xla_cpu_enable_fast_math=false"
    got = xla_setup.with_option(flags)
    assert got == f"--xla_backend_extra_options=a=1,{ENTRY} --xla_cpu_enable_fast_math=false"


def test_without_option_undoes_with_option():
    for flags in [
        "",
        "--xla_force_host_platform_device_count=2",
        "--xla_backend_extra_options=a=1",
    ]:
        assert xla_setup.without_option(xla_setup.with_option(flags)) == flags


def test_a_users_own_value_wins():
    flags = f"--xla_backend_extra_options={xla_setup.OPTION}=2048"
    assert xla_setup.with_option(flags) == flags
    env = {"XLA_FLAGS": flags}
    xla_setup.configure(env)
    assert env == {"XLA_FLAGS": flags}


def test_opt_out_leaves_the_environment_alone():
    env = {"JAXFC_XLA_DEFAULTS": "0"}
    xla_setup.configure(env)
    assert env == {"JAXFC_XLA_DEFAULTS": "0"}


def test_too_late_warns_and_leaves_the_environment_alone():
    import jax

    jax.devices()  # the backend has started: XLA_FLAGS would no longer be read
    env = {}
    with pytest.warns(UserWarning, match="import jaxfc first"):
        xla_setup.configure(env)
    assert env == {}


@pytest.mark.skipif(__import__("os").environ.get("JAXFC_XLA_DEFAULTS") == "0", reason="opted out")
def test_this_process_runs_with_the_option():
    import os

    assert ENTRY in os.environ.get("XLA_FLAGS", "")


def test_cpu_isa_names_the_widest_vector_extension_and_fma():
    from jaxfc.studies import cpu_isa

    avx512 = "processor : 0\nflags : fpu sse4_2 avx avx2 fma avx512f avx512bw\n"
    avx2 = "processor : 0\nflags : fpu sse4_2 avx avx2 fma\n"
    old = "processor : 0\nflags : fpu sse4_2\n"
    isas = [cpu_isa(text).split("-", 1)[1] for text in (avx512, avx2, old)]
    assert isas == ["avx512f-fma", "avx2-fma", "sse4_2"]
    assert cpu_isa("no flags here") == cpu_isa("no flags here").split("-")[0]


def test_portable_bits_cap_the_isa_once_and_a_users_cap_wins(monkeypatch):
    monkeypatch.setattr(xla_setup, "_backend_started", lambda: False)  # as at import
    flags = "--xla_force_host_platform_device_count=2"
    got = xla_setup.with_portable_bits(flags)
    assert got == f"{flags} --xla_cpu_max_isa=SSE4_2"
    assert xla_setup.max_isa(got) == "SSE4_2" and xla_setup.max_isa(flags) is None
    assert xla_setup.with_portable_bits(got) == got
    assert xla_setup.with_portable_bits("--xla_cpu_max_isa=AVX") == "--xla_cpu_max_isa=AVX"
    env = {"JAXFC_PORTABLE_BITS": "1", "JAXFC_XLA_DEFAULTS": "0"}
    xla_setup.configure(env)  # independent of the loop option's opt-out
    assert env["XLA_FLAGS"] == "--xla_cpu_max_isa=SSE4_2"
    env = {"JAXFC_PORTABLE_BITS": "0", "JAXFC_XLA_DEFAULTS": "0"}
    xla_setup.configure(env)
    assert "XLA_FLAGS" not in env


def test_a_bad_portable_bits_value_is_named():
    with pytest.raises(ValueError, match=r"JAXFC_PORTABLE_BITS = 'yes': must be 1"):
        xla_setup.portable_requested({"JAXFC_PORTABLE_BITS": "yes"})
    env = {"JAXFC_PORTABLE_BITS": "yes", "JAXFC_XLA_DEFAULTS": "0"}
    with pytest.warns(UserWarning, match="JAXFC_PORTABLE_BITS = 'yes'"):
        xla_setup.configure(env)
    assert "XLA_FLAGS" not in env
