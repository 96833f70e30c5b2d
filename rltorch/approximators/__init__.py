"""Approximators: feature maps, linear heads on them, and action discretization."""

from rltorch.approximators.discretize import ActionGrid, action_grid
from rltorch.approximators.features import (
    FeatureMap,
    FuzzyGrid,
    IdentityFeatures,
    MLPFeatures,
    Normalized,
    OneHot,
    OnInput,
    PrototypeFeatures,
    RBFGrid,
    TileCoding,
    WrappedFeatures,
)
from rltorch.approximators.heads import LinearHead, LinearPolicy, LinearQ, LinearV

__all__ = [
    "ActionGrid",
    "FeatureMap",
    "FuzzyGrid",
    "IdentityFeatures",
    "LinearHead",
    "LinearPolicy",
    "LinearQ",
    "LinearV",
    "MLPFeatures",
    "Normalized",
    "OnInput",
    "OneHot",
    "PrototypeFeatures",
    "RBFGrid",
    "TileCoding",
    "WrappedFeatures",
    "action_grid",
]
