"""The fault-injection suite: bad inputs and machine faults against every reader, writer and program.
Each case asserts the exit code (or the error class), the one-line message and what is left on disk."""
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "ros"))  # node_helpers (domain ids)
