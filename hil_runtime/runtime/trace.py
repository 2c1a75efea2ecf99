"""The per-tick trace lives in the node layer (``hil_runtime.nodeio.trace``); this name stays importable."""
from ..nodeio.trace import NAN, Trace, TraceStreaming, find_trace, load_trace

__all__ = ["NAN", "Trace", "TraceStreaming", "find_trace", "load_trace"]
