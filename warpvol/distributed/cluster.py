"""The driver's view of the cluster: are there workers, can they import warpvol, do they have the device."""

from __future__ import annotations

import os

__all__ = ["check_workers", "live_workers", "worker_budget"]

# Sent to the workers by value (cloudpickle pickles a function of no importable module by value),
# so a worker without warpvol can run it and say so, instead of failing to unpickle the probe.
_PROBE_SOURCE = '''
def probe(device):
    import importlib, os, socket
    try:
        importlib.import_module("warpvol")
        worker = importlib.import_module("warpvol.distributed.worker")
    except BaseException as exc:
        return {"ok": False, "error": f"{type(exc).__name__}: {exc}", "host": socket.gethostname(),
                "pid": os.getpid()}
    return worker.describe_worker(device)
'''


def _probe():
    namespace = {"__name__": "warpvol_probe"}
    exec(compile(_PROBE_SOURCE, "<warpvol probe>", "exec"), namespace)  # noqa: S102  (our own text)
    return namespace["probe"]


def live_workers(client) -> dict:
    """address -> the scheduler's record of each worker now connected."""
    return dict(client.scheduler_info(n_workers=-1)["workers"]) if _takes_n_workers(client) \
        else dict(client.scheduler_info()["workers"])


def _takes_n_workers(client) -> bool:
    import inspect  # noqa: PLC0415

    try:
        return "n_workers" in inspect.signature(client.scheduler_info).parameters
    except (TypeError, ValueError):
        return False


def check_workers(client, device=None) -> dict:
    """address -> probe report of every worker; RuntimeError naming the worker and the fix when
    there are none, one cannot import warpvol (or has another version than this process), or
    one lacks ``device``."""
    from ..identity import PACKAGE_FILE, version  # noqa: PLC0415

    workers = live_workers(client)
    address = getattr(client.scheduler, "address", "?")
    if not workers:
        raise RuntimeError(f"the Dask cluster at {address} has no workers; start some (`dask worker {address}`, "
                           "LocalCluster(n_workers=2) or dask-cuda's LocalCUDACluster()) or wait for them with "
                           "client.wait_for_workers(n) before making a DistributedRenderer")
    reports = client.run(_probe(), device)
    for addr, info in sorted(reports.items()):
        where = f"worker {addr} (host {info.get('host')}, pid {info.get('pid')})"
        if not info.get("ok"):
            raise RuntimeError(f"{where} cannot import warpvol: {info.get('error')}; install warpvol in the workers' "
                               "environment (pip install 'warpvol[distributed]') or start them from this one")
        if info["version"] != version():
            raise RuntimeError(f"{where} runs warpvol {info['version']} ({info['file']}), this process "
                               f"{version()} ({PACKAGE_FILE}); frames would differ: install one version")
        if "device_error" in info:
            gpu = "" if not str(device).startswith("cuda") else (
                "; for GPUs start one worker per GPU (dask-cuda: LocalCUDACluster(), or `dask cuda worker`)")
            raise RuntimeError(f"{where} has no device {device!r} ({info['device_error']}); it sees "
                               f"{', '.join(info['devices'])}{gpu}")
    return reports


def worker_budget(client, reports: dict, device=None) -> int:
    """Bytes a volume may take on the smallest worker: half its free GPU memory (CUDA), else half
    its Dask memory limit (or of this machine's memory when the limit is 0: none set)."""
    sizes = []
    records = live_workers(client)
    for addr, info in reports.items():
        if "free_memory" in info:
            sizes.append(info["free_memory"] // 2)
            continue
        limit = int(records.get(addr, {}).get("memory_limit") or 0)
        if not limit:
            limit = os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")
        sizes.append(limit // 2)
    return min(sizes)
