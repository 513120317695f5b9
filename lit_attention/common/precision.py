"""The training precision policy: bf16 mixed precision on CPUs that compute bf16 natively.

On a CPU with AMX or AVX512-BF16 (x86) or the BF16 extension (Arm), ``torch.autocast`` in
bfloat16 trains the thesis networks 1.5-4x faster than fp32 (``bench/train.py``); elsewhere
bf16 is emulated and slower, so fp32 stays. On GPUs the choice is Lightning's own (fp32).
Under ``bf16-mixed`` the weights, the optimiser state, the losses and the metrics stay fp32;
only the network's matrix products and convolutions run in bf16. Rollouts and ``act()``
always run in fp32 (``BasePolicy.act``).
"""

from __future__ import annotations

from functools import cache
from pathlib import Path

import torch

BF16_MIXED = "bf16-mixed"
FP32 = "32-true"
_X86_BF16_FLAGS = ("amx_bf16", "avx512_bf16")  # /proc/cpuinfo "flags"
_ARM_BF16_FLAG = "bf16"  # /proc/cpuinfo "Features" (Armv8.6 BF16 extension)


def _cpuinfo_text() -> str:
    try:
        return Path("/proc/cpuinfo").read_text()
    except OSError:
        return ""


def _cpuinfo_flags() -> set[str]:
    text = _cpuinfo_text()
    flags: set[str] = set()
    for line in text.splitlines():
        name, _, value = line.partition(":")
        if name.strip().lower() in ("flags", "features"):
            flags.update(value.split())
    return flags


def _no() -> bool:
    return False


@cache
def native_bf16_features() -> tuple[str, ...]:
    """The CPU features that make bf16 native here (empty when bf16 would be emulated)."""
    found = [flag for flag in _X86_BF16_FLAGS if flag in _cpuinfo_flags()]
    if not found and _ARM_BF16_FLAG in _cpuinfo_flags():
        found = [_ARM_BF16_FLAG]
    if not found:  # no /proc/cpuinfo (macOS, Windows): ask torch's own CPU probes
        probes = {"amx_bf16": "_is_amx_tile_supported", "avx512_bf16": "_is_avx512_bf16_supported"}
        found = [flag for flag, name in probes.items() if getattr(torch.cpu, name, _no)()]
    return tuple(found)


def _cpu_model() -> str:
    for line in _cpuinfo_text().splitlines():
        name, _, value = line.partition(":")
        if name.strip().lower() in ("model name", "hardware") and value.strip():
            return value.strip()
    import platform

    return platform.processor() or platform.machine() or "unknown CPU"


def compute_device(accelerator: object = "auto") -> str:
    """What a fit computes on, for its records: the GPU's name, or the CPU's model, its
    native bf16 features (two CPUs of one name may differ in them) and torch's thread count:
    the same seed gives the same weights only with the same threads (a convolution's sums
    are split by thread), in fp32 and bf16 alike."""
    if not runs_on_cpu(accelerator) and torch.cuda.is_available():
        return torch.cuda.get_device_name()
    features = ", ".join(native_bf16_features()) or "no native bf16"
    return f"{_cpu_model()} ({features}), {torch.get_num_threads()} threads"


def runs_on_cpu(accelerator: object) -> bool:
    """Whether a Trainer ``accelerator`` setting (name or object) trains on the CPU."""
    if not isinstance(accelerator, str):  # an Accelerator, or its class_path from a config
        accelerator = getattr(accelerator, "class_path", type(accelerator).__name__)
    name = accelerator.rsplit(".", 1)[-1].lower()
    if name == "auto":
        mps = getattr(torch.backends, "mps", None)
        return not torch.cuda.is_available() and not (mps is not None and mps.is_available())
    return name.startswith("cpu")


def default_precision(accelerator: object = "auto", model: type | None = None) -> tuple[str, str]:
    """The precision to train with when none is given, and the reason, for one log line.

    A model class whose ``trains_faster_in_fp32`` is true (a network too small for bf16's
    casts to pay, measured in ``bench/train.py``) keeps fp32 on the CPU too.
    """
    if not runs_on_cpu(accelerator):
        return FP32, "Lightning's default on an accelerator"
    if getattr(model, "trains_faster_in_fp32", False):
        return FP32, f"{model.__name__} trains faster in fp32 on the CPU (bench/train.py)"
    features = native_bf16_features()
    if features:
        return BF16_MIXED, f"the CPU computes bf16 natively ({', '.join(features)})"
    return FP32, "this CPU has no native bf16 (no AMX or AVX512-BF16), so bf16 would be slower"
