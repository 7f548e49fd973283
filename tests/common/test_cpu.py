"""CPU capability detection from cpuinfo text (or torch's probes) and the default-precision rule."""
from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from graspsr_lib import paths
from graspsr_lib.common import cpu
from graspsr_lib.common.cpu import (
    FLAGS_OF_INTEREST,
    CpuCapabilities,
    capabilities_from_cpuinfo,
    cpu_capabilities,
    default_precision,
    parse_cpuinfo,
)

# Skylake-SP (this project's CI machine): AVX-512 without VNNI, bf16 or AMX.
SKYLAKE_FLAGS = (
    "fpu vme de pse tsc msr pae mce cx8 apic sep mtrr pge mca cmov pat pse36 clflush mmx fxsr sse sse2 ss ht "
    "syscall nx pdpe1gb rdtscp lm constant_tsc rep_good nopl xtopology nonstop_tsc cpuid tsc_known_freq pni "
    "pclmulqdq ssse3 fma cx16 pcid sse4_1 sse4_2 x2apic movbe popcnt tsc_deadline_timer aes xsave avx f16c "
    "rdrand hypervisor lahf_lm abm 3dnowprefetch fsgsbase tsc_adjust bmi1 hle avx2 smep bmi2 erms invpcid rtm "
    "mpx avx512f avx512dq rdseed adx smap clflushopt clwb avx512cd avx512bw avx512vl xsaveopt xsavec xgetbv1"
)
# Cascade Lake: AVX-512 VNNI, still no bf16.
CASCADE_FLAGS = SKYLAKE_FLAGS + " avx512_vnni"
# Sapphire Rapids: AVX-512 bf16 and AMX.
SAPPHIRE_FLAGS = (SKYLAKE_FLAGS + " avx512_vnni avx512_bf16 avx_vnni amx_bf16 avx512_fp16 amx_tile amx_int8")
# Zen 4: AVX-512 bf16, no AMX.
ZEN4_FLAGS = SKYLAKE_FLAGS.replace("hle ", "").replace("rtm ", "") + " avx512_vnni avx512_bf16"
# Alder Lake class: AVX2 and AVX-VNNI, no AVX-512.
ALDER_FLAGS = "fpu sse sse2 ssse3 sse4_1 sse4_2 avx f16c fma avx2 avx_vnni"
ARM_CPUINFO = "processor\t: 0\nBogoMIPS\t: 50.00\nFeatures\t: fp asimd evtstrm aes pmull sha1 sha2 crc32 bf16\n" \
              "CPU implementer\t: 0x41\nCPU part\t: 0xd0c\n"


def cpuinfo_text(model: str, flags: str, processors: int = 2) -> str:
    """``/proc/cpuinfo`` as Linux writes it: one block per logical processor."""
    block = ("processor\t: {i}\nvendor_id\t: GenuineIntel\ncpu family\t: 6\nmodel\t\t: 85\n"
             "model name\t: {model}\nstepping\t: 4\ncpu MHz\t\t: 2000.000\nflags\t\t: {flags}\n"
             "bugs\t\t: cpu_meltdown spectre_v1\n\n")
    return "".join(block.format(i=i, model=model, flags=flags) for i in range(processors))


@pytest.mark.parametrize(
    ("flags", "expected_true", "precision"),
    [
        (SKYLAKE_FLAGS, {"avx2", "avx512f"}, "fp32"),
        (CASCADE_FLAGS, {"avx2", "avx512f", "avx512_vnni"}, "fp32"),
        (SAPPHIRE_FLAGS, set(FLAGS_OF_INTEREST), "bf16"),
        (ZEN4_FLAGS, {"avx2", "avx512f", "avx512_vnni", "avx512_bf16"}, "bf16"),
        (ALDER_FLAGS, {"avx2", "avx_vnni"}, "fp32"),
    ],
    ids=["skylake", "cascade_lake", "sapphire_rapids", "zen4", "alder_lake"],
)
def test_flags_and_precision_from_cpuinfo(flags: str, expected_true: set[str], precision: str) -> None:
    caps = capabilities_from_cpuinfo(cpuinfo_text("Intel(R) Xeon(R) Processor @ 2.00GHz", flags))
    assert caps is not None and caps.source == "cpuinfo"
    assert caps.model_name == "Intel(R) Xeon(R) Processor @ 2.00GHz"
    assert {name for name in FLAGS_OF_INTEREST if getattr(caps, name)} == expected_true
    assert caps.native_bf16 == (precision == "bf16")
    assert default_precision(caps) == precision


def test_flags_are_whole_words_not_substrings() -> None:
    # avx512_vnni must not count as avx_vnni, nor amx_bf16 appear from avx512_bf16.
    caps = capabilities_from_cpuinfo(cpuinfo_text("x", "avx2 avx512f avx512_vnni avx512_bf16"))
    assert caps is not None
    assert not caps.avx_vnni and not caps.amx_bf16 and not caps.amx_tile
    assert caps.avx512_vnni and caps.avx512_bf16


def test_first_processor_block_is_read() -> None:
    text = cpuinfo_text("first", SKYLAKE_FLAGS, 1) + cpuinfo_text("second", SAPPHIRE_FLAGS, 1)
    assert parse_cpuinfo(text)[0] == "first"
    caps = capabilities_from_cpuinfo(text)
    assert caps is not None and default_precision(caps) == "fp32"


def test_cpuinfo_without_x86_flags_gives_none() -> None:
    assert parse_cpuinfo(ARM_CPUINFO) == (None, frozenset())
    assert capabilities_from_cpuinfo(ARM_CPUINFO) is None
    assert capabilities_from_cpuinfo("") is None


def _fake_torch_probes(monkeypatch: pytest.MonkeyPatch, **answers: bool) -> None:
    import torch

    for name in ("_is_avx2_supported", "_is_avx512_supported", "_is_vnni_supported",
                 "_is_avx512_bf16_supported", "_is_amx_tile_supported"):
        monkeypatch.setattr(torch.cpu, name, lambda value=answers.get(name, False): value, raising=False)
    monkeypatch.setattr(torch.backends.cpu, "get_cpu_capability",
                        lambda: "AVX512" if answers.get("_is_avx512_supported") else "AVX2")


@pytest.mark.parametrize("native", [True, False], ids=["torch_says_amx", "torch_says_avx512_only"])
def test_torch_fallback_without_cpuinfo_flags(tmp_path: Path, monkeypatch: pytest.MonkeyPatch, native: bool) -> None:
    pytest.importorskip("torch")
    _fake_torch_probes(monkeypatch, _is_avx2_supported=True, _is_avx512_supported=True, _is_vnni_supported=native,
                       _is_avx512_bf16_supported=native, _is_amx_tile_supported=native)
    fake = tmp_path / f"cpuinfo_{native}"
    fake.write_text(ARM_CPUINFO)
    caps = cpu_capabilities(cpuinfo=fake, ask_torch=False)
    assert caps.source == "torch" and caps.torch_capability == "AVX512"
    assert caps.avx512f and caps.avx2
    assert caps.avx512_vnni == native and not caps.avx_vnni
    assert caps.amx_bf16 == native and caps.amx_int8 == native and caps.avx512_bf16 == native
    assert default_precision(caps) == ("bf16" if native else "fp32")


def test_missing_cpuinfo_falls_back_to_torch(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    pytest.importorskip("torch")
    _fake_torch_probes(monkeypatch, _is_avx2_supported=True)
    caps = cpu_capabilities(cpuinfo=tmp_path / "no_such_cpuinfo")
    assert caps.source == "torch" and caps.avx2 and not caps.avx512f and caps.model_name is None
    assert default_precision(caps) == "fp32"


def test_this_machine_agrees_with_torch() -> None:
    torch = pytest.importorskip("torch")
    if not cpu.CPUINFO.is_file():
        pytest.skip("no /proc/cpuinfo on this machine")
    caps = cpu_capabilities()
    if caps.source != "cpuinfo":
        pytest.skip("this /proc/cpuinfo has no x86 flags")
    assert caps.torch_capability == torch.backends.cpu.get_cpu_capability()
    assert caps.avx2 == torch.cpu._is_avx2_supported()
    assert caps.avx512f == torch.cpu._is_avx512_supported()
    assert caps.avx512_bf16 == torch.cpu._is_avx512_bf16_supported()
    assert caps.amx_tile == torch.cpu._is_amx_tile_supported()


def test_record_is_plain_json() -> None:
    caps = capabilities_from_cpuinfo(cpuinfo_text("m", SAPPHIRE_FLAGS), torch_capability="AVX512")
    assert caps is not None
    record = json.loads(json.dumps(caps.as_record()))
    assert record["native_bf16"] is True and record["default_precision"] == "bf16"
    assert record["model_name"] == "m" and record["torch_capability"] == "AVX512" and record["source"] == "cpuinfo"
    assert set(FLAGS_OF_INTEREST) <= set(record)


def test_default_precision_without_argument_follows_this_machine() -> None:
    caps = cpu_capabilities(ask_torch=False)
    assert default_precision() == ("bf16" if caps.avx512_bf16 or caps.amx_bf16 else "fp32")


def test_import_and_detection_do_not_import_torch() -> None:
    code = ("import sys\nfrom graspsr_lib.common.cpu import cpu_capabilities, default_precision\n"
            "caps = cpu_capabilities(ask_torch=False)\ndefault_precision()\n"
            "assert caps.source != 'cpuinfo' or 'torch' not in sys.modules, sorted(sys.modules)\n"
            "print(caps.source)\n")
    done = subprocess.run([sys.executable, "-c", code], cwd=paths.REPO_ROOT, capture_output=True, text=True,
                          timeout=120)
    assert done.returncode == 0, done.stderr


def test_machine_records_capabilities() -> None:
    pytest.importorskip("torch")
    from graspsr_lib.common.provenance import machine

    facts = machine()
    assert facts["cpu_capabilities"] == cpu_capabilities().as_record()
    fields = {k: v for k, v in facts["cpu_capabilities"].items() if k not in ("native_bf16", "default_precision")}
    assert CpuCapabilities(**fields) == cpu_capabilities()  # the record holds every field, nothing renamed
