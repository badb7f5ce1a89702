"""The encoder-name grammar, parsed in one place (timm's ``parse_model_name`` feeding
``create_model``): a zoo name (``rrl``, ``hindex``), ``timm:<model>`` or
``package.module:factory``. Validation, ``load_encoder``, the RL features, sweeps and reports
all go through ``parse_encoder_name``; nothing else splits an encoder name. Torch-free
(``hindex_repr.load.check_encoder_name`` also checks that a parsed name exists)."""

from __future__ import annotations

import re
from dataclasses import dataclass
from typing import Literal

from .errors import UnknownEncoderError

Kind = Literal["zoo", "timm", "factory"]
_FACTORY = re.compile(r"([A-Za-z_][\w.]*):([A-Za-z_]\w*)")
USAGE = "a zoo name (hindex-repr list), timm:<model> or package.module:factory"


@dataclass(frozen=True)
class EncoderName:
    """A parsed encoder name."""

    text: str
    """As given."""
    kind: Kind
    target: str
    """The zoo name (lower case), the timm model, or ``package.module:factory``."""

    @property
    def external(self) -> bool:
        """Outside the zoo (timm or a user's factory): no registry entry, no per-task weights."""
        return self.kind != "zoo"

    @property
    def module(self) -> str:
        """A factory's module (``package.module``)."""
        return self.target.partition(":")[0]

    @property
    def factory(self) -> str:
        """A factory's callable name."""
        return self.target.partition(":")[2]

    @property
    def slug(self) -> str:
        """As a folder-name part (``timm:resnet18`` -> ``timm-resnet18``)."""
        return self.text.replace(":", "-").replace("/", "-")


def parse_encoder_name(name: str) -> EncoderName:
    """``name`` parsed by the grammar (existence is checked by ``check_encoder_name``);
    a malformed name raises ``UnknownEncoderError`` naming the grammar."""
    if not isinstance(name, str) or not name.strip():
        raise UnknownEncoderError(f"encoder name {name!r}: use {USAGE}")
    name = name.strip()
    if name.startswith("timm:"):
        if len(name) == len("timm:"):
            raise UnknownEncoderError(f"encoder {name!r}: give a model after timm:, e.g. timm:resnet18")
        return EncoderName(name, "timm", name[len("timm:") :])
    if ":" in name:
        if not _FACTORY.fullmatch(name):
            raise UnknownEncoderError(f"encoder {name!r}: use {USAGE}")
        return EncoderName(name, "factory", name)
    return EncoderName(name, "zoo", name.lower())
