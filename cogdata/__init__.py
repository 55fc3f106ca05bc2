"""cogdata: the multimodal driving EEG dataset (layout, loader, validation, simulator).

Imports without torch, gymnasium or matplotlib.
"""

from .dataset import Dataset, Recording, Window
from .entities import RecordingKey
from .errors import DatasetError, StreamNotAvailable

__all__ = [
    "Dataset",
    "DatasetError",
    "Recording",
    "RecordingKey",
    "StreamNotAvailable",
    "Window",
    "validate",
]
__version__ = "0.1.0"


def validate(root, **kwargs):
    """Validate a dataset; see :func:`cogdata.validation.validate`."""
    from .validation import validate as _validate

    return _validate(root, **kwargs)
