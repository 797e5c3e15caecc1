"""uwpose.machine: the processor kinds this project runs on, told apart from cpuinfo."""

from __future__ import annotations

import pytest

from uwpose import machine
from uwpose.train import resolve_precision

BASE = "fpu sse sse2 avx fma"


def cpuinfo(name: str, family: int, model: int, flags: str) -> str:
    entry = (
        f"processor\t: {{n}}\nvendor_id\t: x\ncpu family\t: {family}\nmodel\t\t: {model}\n"
        f"model name\t: {name}\nflags\t\t: {BASE} {flags}\n\n"
    )
    return entry.format(n=0) + entry.format(n=1)


XEON = cpuinfo(
    "Intel(R) Xeon(R) Platinum 8481C CPU @ 2.70GHz", 6, 143,
    "avx2 avx512f avx512_vnni avx512_bf16 amx_bf16 amx_tile amx_int8",
)  # fmt: skip
ZEN4 = cpuinfo("AMD EPYC 9B14", 25, 17, "avx2 avx512f avx512_vnni avx512_bf16")
ZEN3 = cpuinfo("AMD EPYC", 25, 1, "avx2")
ZEN2 = cpuinfo("AMD EPYC", 23, 49, "avx2")
UNKNOWN = cpuinfo("AMD EPYC", 25, 999, "avx2")


@pytest.mark.parametrize(
    ("text", "amx", "fast_bf16", "vnni", "words"),
    [
        (XEON, True, True, True, ["Xeon", "(Sapphire Rapids, family 6 model 143)", "AMX tiles"]),
        (ZEN4, False, True, True, ["(Zen 4, family 25 model 17)", "no AMX, AVX-512-BF16"]),
        (ZEN3, False, False, False, ["EPYC (Zen 3, family 25 model 1)", "; avx2;", "fp32"]),
        (ZEN2, False, False, False, ["EPYC (Zen 2, family 23 model 49)", "fp32 training"]),
        (UNKNOWN, False, False, False, ["EPYC (family 25 model 999)", "fp32 training"]),
    ],
    ids=["xeon_amx", "zen4", "zen3", "zen2", "unknown_generation"],
)
def test_each_processor_kind_is_named_with_what_decides_its_speed(
    text, amx, fast_bf16, vnni, words
) -> None:
    cpu = machine.parse_cpuinfo(text, cores=2)
    assert (cpu.amx, cpu.fast_bf16, cpu.vnni) == (amx, fast_bf16, vnni)
    line = cpu.describe()
    assert "2 cores" in line
    for word in words:
        assert word in line, line


def test_an_unreadable_cpuinfo_still_names_a_processor(tmp_path) -> None:
    cpu = machine.processor(tmp_path / "missing")
    assert cpu.model and not cpu.flags and not cpu.fast_bf16
    assert "no AVX2" in cpu.describe()


def test_auto_precision_follows_the_processor(monkeypatch) -> None:
    for text, expected in ((XEON, "bf16-mixed"), (ZEN4, "bf16-mixed"), (ZEN3, "32-true")):
        cpu = machine.parse_cpuinfo(text, cores=2)
        monkeypatch.setattr("uwpose.train.processor", lambda cpu=cpu: cpu)
        assert resolve_precision("auto", "cpu") == expected
    assert resolve_precision("32-true", "cpu") == "32-true"


def test_the_header_line_says_whether_amx_is_used_once_torch_is_loaded() -> None:
    import torch

    line = machine.describe()
    assert line.startswith("CPU: ")
    assert f"torch {torch.__version__}" in line
    assert ("AMX used" in line) == bool(machine.amx_in_use())
