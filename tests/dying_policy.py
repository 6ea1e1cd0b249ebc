"""A policy whose first construction kills its process (imported by Ray workers in the tests)."""

import os
from pathlib import Path

from splitcbf_env.agents import CBFBaseline


class DyingCBF(CBFBaseline):
    """The CBF baseline, except that the first one built (per armed marker) exits its process."""

    def __init__(self, env):
        """Exit with status 1 if the marker is missing (writing it first), else build."""
        marker = Path(os.environ["SPLITCBF_DYING_MARKER"])
        if not marker.exists():
            marker.write_text(str(os.getpid()))
            os._exit(1)
        super().__init__(env)
