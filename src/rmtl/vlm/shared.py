"""One VLM per node or GPU, shared by every run on it (``vlm.backend: ray``).

A sweep puts several runs on one machine; each loading its own copy of a large open_clip model
(PE-Core-bigG is ~9 GiB in fp32, 4.5 GiB in bf16) caps how many fit. With ``vlm.backend: ray`` a run does not load
the model: :class:`RayEmbedder` sends its frames to a named Ray actor, :class:`SharedEmbedder`,
that holds the model once and embeds the frames of all runs, concatenating the requests that
arrive within ``vlm.ray.batch_wait_ms`` (or while a forward pass runs) into one pass of at most
``vlm.ray.max_batch`` images.

* The actor is found by name, so the first run on a node creates it and the others join it. The
  name is the node, the GPU the run sees (``CUDA_VISIBLE_DEVICES``), and a hash of everything that
  changes the embeddings: model, weights, input size, precision, device -- and, for random
  weights, the run's seed (random weights are drawn from ``run.seed``, so two seeds are two
  different models and get two actors).
* The actor is detached: it outlives the run that created it and lives as long as the Ray
  cluster (a sweep that started its own local Ray instance stops them at the end; on a cluster
  it joined, they stay for other sweeps: :func:`stop_shared_embedders` removes them).
* It asks Ray for no CPU or GPU of its own, so it never blocks a trial from being scheduled; its
  work is done while the runs that asked for it wait on the answer.
* It embeds images only; each run keeps the tiny text embeddings and the projection scorer, so a
  run scores exactly as it would in-process (tested bit for bit on the CPU).
* A model that cannot be loaded is a one-line :class:`~rmtl.errors.WeightsError` in the run, and
  the failed actor is removed so that a corrected config can create it again.
"""

from __future__ import annotations

import asyncio
import contextlib
import hashlib
import json
import os

import numpy as np
import torch

from rmtl.errors import ClusterError, RmtlError, WeightsError
from rmtl.vlm.protocols import ImageEmbedder

NAMESPACE = "rmtl"
NAME_PREFIX = "rmtl-vlm-"


def _import_ray():
    try:
        import ray
    except ImportError:
        raise RmtlError(
            "vlm.backend=ray needs Ray: pip install 'rmtl[ray]' (or use vlm.backend=local)"
        ) from None
    return ray


def model_key(vlm, seed: int) -> str:
    """A short hash of what determines the embeddings (the actor's identity)."""
    spec = {
        "model": vlm.model,
        "pretrained": vlm.pretrained,
        "image_size": vlm.image_size,
        "precision": vlm.precision,
        "device": vlm.device,
        "threads": vlm.ray.threads,
        # random weights come from the run's seed: another seed is another model
        "seed": seed if vlm.pretrained is None else None,
    }
    return hashlib.sha1(json.dumps(spec, sort_keys=True).encode()).hexdigest()[:12]


class SharedEmbedder:
    """The actor's body: an :class:`~rmtl.vlm.embedder.OpenClipEmbedder` behind a batching queue.

    Args mirror :class:`~rmtl.vlm.embedder.OpenClipEmbedder`, plus ``seed`` (random weights are
    drawn from it exactly as an in-process run draws them), ``batch_wait_ms``, ``max_batch`` and
    ``threads``. Loading errors are kept and reported by :meth:`info`, not raised, so the run
    that asked can print them as one line.
    """

    def __init__(
        self,
        model_name: str,
        pretrained: str | None,
        device: str,
        precision: str,
        image_size: int | None,
        seed: int,
        batch_wait_ms: float = 2.0,
        max_batch: int = 256,
        threads: int | None = None,
    ):
        self.error: str | None = None
        self.embedder = None
        if threads:
            torch.set_num_threads(int(threads))
        try:
            from rmtl.vlm.embedder import OpenClipEmbedder

            with torch.random.fork_rng(devices=[]):
                torch.manual_seed(seed)
                self.embedder = OpenClipEmbedder(
                    model_name,
                    pretrained,
                    device=device,
                    precision=precision,
                    image_size=image_size,
                )
        except Exception as exc:  # noqa: BLE001 - reported to the run by info()
            self.error = str(exc) or type(exc).__name__
        self.wait_s = float(batch_wait_ms) / 1000.0
        self.max_batch = int(max_batch)
        self._pending: list[tuple[np.ndarray, asyncio.Future]] = []
        self._flusher: asyncio.Task | None = None
        self.requests = 0
        self.passes = 0
        self.images = 0

    async def info(self) -> dict:
        e = self.embedder
        return {
            "error": self.error,
            "pid": os.getpid(),
            "input_size": e.input_size if e else None,
            "device": str(e.device) if e else None,
            "requests": self.requests,
            "passes": self.passes,
            "images": self.images,
            "param_bytes": sum(
                t.numel() * t.element_size() for t in (*e.model.parameters(), *e.model.buffers())
            )
            if e
            else 0,
        }

    async def embed_text(self, prompts: list[str]) -> np.ndarray:
        return self.embedder.embed_text(list(prompts)).cpu().numpy()

    async def embed_images(self, frames: np.ndarray) -> np.ndarray:
        """uint8 ``(N, H, W, 3)`` -> float32 ``(N, D)``, batched with other runs' requests."""
        fut = asyncio.get_running_loop().create_future()
        self._pending.append((frames, fut))
        self.requests += 1
        if self._flusher is None:
            self._flusher = asyncio.ensure_future(self._flush())
        return await fut

    async def _flush(self) -> None:
        if self.wait_s > 0:
            await asyncio.sleep(self.wait_s)
        while self._pending:
            take, n = [], 0
            while self._pending and (not take or n + len(self._pending[0][0]) <= self.max_batch):
                item = self._pending.pop(0)
                take.append(item)
                n += len(item[0])
            # frames of different sizes cannot share a pass: keep the first size, requeue the rest
            shape = take[0][0].shape[1:]
            same = [t for t in take if t[0].shape[1:] == shape]
            self._pending[:0] = [t for t in take if t[0].shape[1:] != shape]
            try:
                out = self.embedder.embed_images(np.concatenate([f for f, _ in same]))
                out = out.cpu().numpy()
                self.passes += 1
                self.images += len(out)
                i = 0
                for f, fut in same:
                    fut.set_result(out[i : i + len(f)])
                    i += len(f)
            except Exception as exc:  # noqa: BLE001 - every waiting run gets the error
                for _, fut in same:
                    if not fut.done():
                        fut.set_exception(exc)
            await asyncio.sleep(0)  # let requests that came in during the pass join the next
        self._flusher = None


def check_ray_address(address: str | None = None, timeout: float = 5.0) -> None:
    """A cluster address (``address``, else ``RAY_ADDRESS``) that does not answer is a one-line
    :class:`~rmtl.errors.ClusterError` within ``timeout`` seconds (``ray.init`` retries for minutes).
    No address, ``auto`` and ``local`` are left to Ray."""
    import socket

    addr = address or os.environ.get("RAY_ADDRESS") or ""
    if addr in ("", "auto", "local"):
        return
    name = "--address" if address else "RAY_ADDRESS"
    hostport = addr.split("://", 1)[1] if "://" in addr else addr
    host, _, port = hostport.rstrip("/").rpartition(":")
    try:
        socket.create_connection((host or "localhost", int(port)), timeout=timeout).close()
    except (OSError, ValueError) as exc:
        why = "not HOST:PORT" if isinstance(exc, ValueError) else (exc.strerror or str(exc))
        raise ClusterError(
            f"{name} {addr}: no Ray cluster answers there ({why}); start it (ray start --head) "
            f"or point {name} at a running one"
            + (", or unset RAY_ADDRESS to start a local one" if not address else "")
        ) from None


def connect(address: str | None = None):
    """Join the Ray cluster (``address``, else ``RAY_ADDRESS``, else a new local instance)."""
    ray = _import_ray()
    if not ray.is_initialized():
        check_ray_address(address)
        address = address or os.environ.get("RAY_ADDRESS") or None
        ray.init(
            address=address,
            namespace=NAMESPACE,
            log_to_driver=False,
            include_dashboard=False,
            ignore_reinit_error=True,
            configure_logging=False,
        )
    return ray


def actor_name(vlm, seed: int) -> str:
    ray = _import_ray()
    node = ray.get_runtime_context().get_node_id()[:12]
    gpu = os.environ.get("CUDA_VISIBLE_DEVICES", "").split(",")[0].strip()
    gpu_tag = f"-gpu{gpu}" if gpu and vlm.device != "cpu" else ""
    return f"{NAME_PREFIX}{model_key(vlm, seed)}-{node}{gpu_tag}"


def get_shared_embedder(vlm, seed: int):
    """The node's (or GPU's) shared embedder actor for this model, created if it is not there."""
    ray = connect(vlm.ray.address)
    from ray.util.scheduling_strategies import NodeAffinitySchedulingStrategy

    name = actor_name(vlm, seed)
    env = {}
    gpu = os.environ.get("CUDA_VISIBLE_DEVICES")
    if gpu is not None:  # the actor uses the GPU the run was given, not whichever Ray picks
        env["CUDA_VISIBLE_DEVICES"] = gpu
    cls = ray.remote(SharedEmbedder)
    return cls.options(
        name=name,
        namespace=NAMESPACE,
        lifetime="detached",
        get_if_exists=True,
        num_cpus=0,
        num_gpus=0,
        max_concurrency=256,
        scheduling_strategy=NodeAffinitySchedulingStrategy(
            ray.get_runtime_context().get_node_id(), soft=False
        ),
        runtime_env={"env_vars": env} if env else None,
    ).remote(
        vlm.model,
        vlm.pretrained,
        vlm.device,
        vlm.precision,
        vlm.image_size,
        seed,
        vlm.ray.batch_wait_ms,
        vlm.ray.max_batch,
        vlm.ray.threads,
    )


class RayEmbedder(ImageEmbedder):
    """The run's side: the embedder interface of :class:`~rmtl.vlm.embedder.OpenClipEmbedder`
    (``embed_text``, ``embed_images``, ``device``, ``input_size``, ``random_weights``), answered by
    the shared actor.

    Args:
        vlm: The run's ``vlm`` config section (``backend: ray``).
        seed: The run's seed (random weights only).
    """

    device = torch.device("cpu")

    def __init__(self, vlm, seed: int):
        ray = _import_ray()
        self._ray = ray
        self.pretrained = vlm.pretrained
        self.actor = get_shared_embedder(vlm, seed)
        try:
            info = ray.get(self.actor.info.remote())
        except Exception as exc:  # noqa: BLE001 - the actor could not even start
            raise WeightsError(f"shared VLM scorer failed to start: {_first_line(exc)}") from None
        if info["error"]:
            with contextlib.suppress(Exception):
                ray.kill(self.actor)  # a corrected config can create it again
            raise WeightsError(info["error"])
        self.info = info

    @property
    def input_size(self) -> int:
        return int(self.info["input_size"])

    @property
    def random_weights(self) -> bool:
        return self.pretrained is None

    def stats(self) -> dict:
        return self._ray.get(self.actor.info.remote())

    def embed_text(self, prompts: list[str]) -> torch.Tensor:
        return torch.from_numpy(
            np.array(self._ray.get(self.actor.embed_text.remote(list(prompts))))
        )

    def embed_images(self, frames) -> torch.Tensor:
        x = np.ascontiguousarray(np.asarray(frames), dtype=np.uint8)
        return torch.from_numpy(np.array(self._ray.get(self.actor.embed_images.remote(x))))


def stop_shared_embedders() -> int:
    """Kill every shared embedder actor in the cluster this process is connected to."""
    ray = _import_ray()
    if not ray.is_initialized():
        return 0
    from ray.util import list_named_actors

    n = 0
    for a in list_named_actors(all_namespaces=True):
        name, ns = (a["name"], a["namespace"]) if isinstance(a, dict) else (a, NAMESPACE)
        if ns == NAMESPACE and name.startswith(NAME_PREFIX):
            with contextlib.suppress(Exception):
                ray.kill(ray.get_actor(name, namespace=ns))
                n += 1
    return n


def _first_line(exc: BaseException) -> str:
    text = " ".join(str(exc).split()) or type(exc).__name__
    return text[:300]
