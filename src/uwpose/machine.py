"""The processor a run ran on, as every benchmark and timing prints it beside its figures.

Speed on a CPU depends on its instruction sets more than on its clock: bf16 is fast only
with AVX-512-BF16 or AMX tiles (an Intel Xeon since Sapphire Rapids has both; an AMD
EPYC Zen 4 has AVX-512-BF16 without AMX), int8 matrix products only with VNNI, and on
AVX2 alone (an AMD EPYC Zen 2 or Zen 3) training runs in fp32 at about half the speed.
Figures measured on one kind do not carry over to another, so each names the kind it
came from, with its core generation where cpuinfo's numbers are known (``CORES``).

Standard library only (benchmarks of the data stages import no torch); the AMX state
is read from torch where the caller has imported it.
"""

from __future__ import annotations

import os
import platform
import sys
from dataclasses import dataclass
from pathlib import Path

# The /proc/cpuinfo flags that decide which kernels run, in the order they are printed.
FLAGS = ("avx2", "avx512f", "avx512_vnni", "avx_vnni", "avx512_bf16", "amx_tile", "amx_bf16")

# cpuinfo's (cpu family, model) -> core generation, for the server processors a cloud
# machine of this kind may be (a virtual machine often names its processor only "AMD
# EPYC"; the generation decides its speed). Families do not overlap between the vendors.
CORES = {
    ("6", "85"): "Skylake-SP / Cascade Lake",
    ("6", "106"): "Ice Lake-SP",
    ("6", "143"): "Sapphire Rapids",
    ("6", "207"): "Emerald Rapids",
    ("6", "173"): "Granite Rapids",
    ("23", "1"): "Zen",
    ("23", "49"): "Zen 2",
    ("25", "1"): "Zen 3",
    ("25", "17"): "Zen 4",
    ("25", "160"): "Zen 4c",
    ("26", "2"): "Zen 5",
    ("26", "17"): "Zen 5c",
}


@dataclass(frozen=True)
class Processor:
    model: str
    cores: int  # the cores this process may run on, not the machine's
    flags: frozenset[str]
    # cpuinfo's family and model numbers: a virtual machine may name its processor only
    # "AMD EPYC", and family 25 is Zen 3 at model 1 and Zen 4 at model 17.
    family: str = ""
    model_number: str = ""

    @property
    def core(self) -> str | None:
        """The core generation ('Zen 3', 'Sapphire Rapids'), None where not in CORES."""
        return CORES.get((self.family, self.model_number))

    @property
    def amx(self) -> bool:
        return {"amx_tile", "amx_bf16"} <= self.flags

    @property
    def fast_bf16(self) -> bool:
        """bf16 computed natively (AVX-512-BF16 or AMX), not emulated."""
        return self.amx or "avx512_bf16" in self.flags

    @property
    def vnni(self) -> bool:
        """int8 dot products in one instruction (AVX-512-VNNI or AVX-VNNI)."""
        return bool({"avx512_vnni", "avx_vnni"} & self.flags)

    def describe(self) -> str:
        """e.g. 'AMD EPYC (Zen 3, family 25 model 1), 2 cores; avx2; no AMX, no fast bf16
        (fp32 training)'."""
        isa = " ".join(f for f in FLAGS if f in self.flags) or "no AVX2"
        if self.amx:
            bf16 = "AMX tiles"
        elif self.fast_bf16:
            bf16 = "no AMX, AVX-512-BF16"
        else:
            bf16 = "no AMX, no fast bf16 (fp32 training)"
        core = f"{self.core}, " if self.core else ""
        numbers = f" ({core}family {self.family} model {self.model_number})" if self.family else ""
        return f"{self.model}{numbers}, {self.cores} cores; {isa}; {bf16}"


def parse_cpuinfo(text: str, cores: int) -> Processor:
    """A Processor from the text of /proc/cpuinfo (the first processor's entry)."""
    first: dict[str, str] = {}
    for line in text.splitlines():
        key, _, value = line.partition(":")
        first.setdefault(key.strip(), value.strip())
    model = first.get("model name") or platform.processor() or platform.machine()
    flags = frozenset(first.get("flags", "").split())
    return Processor(model, cores, flags, first.get("cpu family", ""), first.get("model", ""))


def processor(cpuinfo: str | os.PathLike = "/proc/cpuinfo") -> Processor:
    """This machine's processor; an unknown model and no flags where cpuinfo is unreadable."""
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    try:
        text = Path(cpuinfo).read_text(encoding="utf-8")
    except OSError:
        text = ""
    return parse_cpuinfo(text, cores or 1)


def amx_in_use() -> bool | None:
    """Whether oneDNN may use AMX tiles in this process (the kernel grants them per
    process); None when torch is not imported, so the answer is unknown."""
    torch = sys.modules.get("torch")
    supported = getattr(getattr(torch, "cpu", None), "_is_amx_tile_supported", None)
    if supported is None:  # no torch, or one without these (private) probes
        return None
    return bool(supported() and torch.cpu._init_amx())


def describe() -> str:
    """One line for a benchmark's header: the processor and, with torch, its AMX use."""
    line = f"CPU: {processor().describe()}"
    used = amx_in_use()
    if used is not None:
        torch = sys.modules["torch"]
        line += f"; torch {torch.__version__} kernels {torch.backends.cpu.get_cpu_capability()}"
        line += ", AMX used" if used else ", AMX not used"
    return line
