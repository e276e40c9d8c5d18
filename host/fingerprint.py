"""Device fingerprints: what a tuning result was measured on, precisely enough to tell CPUs apart.

An OpenCL device name does not tell two CPUs apart that share it: PoCL calls every EPYC
"pthread-AMD EPYC", whatever its generation, and the best design point differs between them
(docs/pocl.md: Zen 3 wants the per-lane gathers, the Xeon the lane loops). A fingerprint is the
OpenCL platform and device name, the driver and OpenCL versions and, for a CPU device, the CPU's
vendor, family, model and model name from ``/proc/cpuinfo`` (``platform.processor()`` elsewhere).
:func:`fingerprint_id` is a short stable hash of it: tuning files, sweep caches and the Ray
resource that pins a sweep point to a kind of machine (docs/tuning.md) are keyed by it.
"""
from __future__ import annotations

import hashlib
import json
import platform
from pathlib import Path

#: the fields of a fingerprint, in order
FIELDS = ("platform", "device", "driver_version", "device_version", "cpu_vendor", "cpu_family",
          "cpu_model", "cpu_model_name")


def cpu_info(cpuinfo: str | Path = "/proc/cpuinfo") -> dict:
    """Vendor, family, model and model name of the first processor listed (strings)."""
    out = {"cpu_vendor": "", "cpu_family": "", "cpu_model": "", "cpu_model_name": ""}
    keys = {"vendor_id": "cpu_vendor", "cpu family": "cpu_family", "model": "cpu_model",
            "model name": "cpu_model_name", "CPU implementer": "cpu_vendor",
            "CPU architecture": "cpu_family", "CPU part": "cpu_model"}
    try:
        text = Path(cpuinfo).read_text(errors="replace")
    except OSError:
        text = ""
    for line in text.splitlines():
        if not line.strip():
            if any(out.values()):
                break  # the first processor's block only
            continue
        name, _, value = line.partition(":")
        field = keys.get(name.strip())
        if field and not out[field]:
            out[field] = value.strip()
    if not any(out.values()):
        out["cpu_model_name"] = platform.processor() or platform.machine()
    return out


def device_fingerprint(device) -> dict:
    """The fingerprint of a pyopencl device (see the module docstring)."""
    import pyopencl as cl

    fp = {"platform": device.platform.name.strip(), "device": device.name.strip(),
          "driver_version": str(device.driver_version).strip(),
          "device_version": str(device.version).strip()}
    is_cpu = bool(device.type & cl.device_type.CPU)
    cpu = cpu_info() if is_cpu else {k: "" for k in FIELDS[4:]}
    fp.update(cpu)
    return {k: fp.get(k, "") for k in FIELDS}


def fingerprint_id(fp: dict) -> str:
    """A 10-hex-digit hash of a fingerprint (stable across runs and machines)."""
    text = json.dumps({k: str(fp.get(k, "")) for k in FIELDS}, sort_keys=True)
    return hashlib.sha256(text.encode()).hexdigest()[:10]


def matches(file_fp: dict, fp: dict | None) -> bool:
    """Whether a tuning file's fingerprint applies to the device fingerprint ``fp``: every field
    the file names is equal (a file may leave fields out to apply more widely)."""
    if fp is None:
        return False
    return all(str(fp.get(k, "")) == str(v) for k, v in file_fp.items() if k in FIELDS)


def ray_resource(fp: dict) -> str:
    """The Ray custom resource a node offers for this kind of device (docs/tuning.md)."""
    return f"lsdflow-device-{fingerprint_id(fp)}"
