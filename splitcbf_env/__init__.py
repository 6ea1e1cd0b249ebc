"""splitcbf-env: split time-varying control barrier functions for multi-robot deadline tasks."""

from .config import Scenario, ScenarioError, load_scenario

__all__ = ["Scenario", "ScenarioError", "load_scenario"]
__version__ = "0.1.0"
