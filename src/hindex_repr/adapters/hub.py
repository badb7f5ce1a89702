"""Publishing and fetching adapters through the Hugging Face hub.

A hub repository for an adapter is the folder ``save_adapter(model, folder)`` writes:
``adapter.safetensors`` plus a model card. Downloads obey ``HF_HUB_OFFLINE``.
"""

from __future__ import annotations

import os
import re
from pathlib import Path

from .files import ADAPTER_FILENAME, read_adapter

_REPO_ID = re.compile(r"^[\w.-]+/[\w.-]+$")


def looks_like_repo_id(ref: str) -> bool:
    """``org/name`` that is not also a local path."""
    return bool(_REPO_ID.match(ref)) and not Path(ref).exists()


def download_adapter(repo_id: str, *, revision: str | None = None) -> Path:
    """Fetch ``adapter.safetensors`` from a hub repository (or the local HF cache offline)."""
    from huggingface_hub import hf_hub_download

    from ..weights import is_offline

    return Path(
        hf_hub_download(repo_id=repo_id, filename=ADAPTER_FILENAME, revision=revision, local_files_only=is_offline())
    )


def push_adapter(
    folder: str | os.PathLike[str], repo_id: str, *, private: bool = False, token: str | None = None
) -> str:
    """Upload an adapter folder (``adapter.safetensors`` + README.md) to a hub repository."""
    from huggingface_hub import HfApi

    read_adapter(folder)  # refuse to publish something that is not a valid adapter
    api = HfApi(token=token)
    api.create_repo(repo_id, private=private, exist_ok=True)
    info = api.upload_folder(folder_path=str(folder), repo_id=repo_id, commit_message="Upload H-InDex adapter")
    return str(info)
