"""The native half of saqa (python/src/lib.rs), private. The public API is
declared once, typed, in saqa/*.py, which wrap these names."""

from typing import Any

__version__: str

class SaqaError(ValueError):
    def __init__(self, message: str) -> None: ...

def __getattr__(name: str) -> Any: ...
