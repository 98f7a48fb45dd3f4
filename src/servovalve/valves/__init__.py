"""Valve models: simplified (pressure and flow formulations) and the HF four-edge valve."""

from .registry import MODELS, Valve, ValveModel, get_model, model_names, parse_models

__all__ = ["MODELS", "Valve", "ValveModel", "get_model", "model_names", "parse_models"]
