"""The registry of procedural shape families, one class of the pretraining corpus each."""

from __future__ import annotations

from collections.abc import Callable, Mapping
from types import MappingProxyType

import numpy as np

from model_export.corpus import (
    assemblies,
    cloth_like,
    composites,
    primitives,
    revolution,
    vehicles,
)
from model_export.corpus.meshes import Mesh

ShapeFamily = Callable[[np.random.Generator], Mesh]
"""Draws one random member of a family; all randomness comes from the Generator."""

PROCEDURAL_FAMILIES: Mapping[str, ShapeFamily] = MappingProxyType(
    {
        **revolution.FAMILIES,
        **assemblies.FAMILIES,
        **vehicles.FAMILIES,
        **composites.FAMILIES,
        **primitives.FAMILIES,
    }
)
"""Family name -> generator, in a fixed order that fixes the class indices."""

CLOTH_LIKE_FAMILIES: Mapping[str, ShapeFamily] = MappingProxyType(dict(cloth_like.FAMILIES))
"""Thin sheets and shells (`model_export.corpus.cloth_like`): classes of the widened corpus only,
after all the others."""
