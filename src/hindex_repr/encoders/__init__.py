"""Encoder families; importing this package registers every zoo encoder."""

from . import resnet, vit  # noqa: F401
