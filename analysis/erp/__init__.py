"""The ERP study on cleaned recordings: epochs, statistics, figures and labels.

==============  ======================================================================
module          what it holds
==============  ======================================================================
``epochs``      epochs around an event, the gaze check and the drop reasons
``evoked``      per-subject and grand-average ERPs, peaks (either polarity), P3 defaults
``clusters``    cluster permutation tests (trial level and group level)
``latency``     single-trial P3 latency and its correlation with the reaction time
``stats``       all statistics in one ``stats.json`` dict, the per-trial table
``figures``     the figures of ``cogreward erp``
``labels``      the study's high/low ERP label rule
``outputs``     what both commands share: ``derivatives/erp``, inputs, trial counts
``run_erp``     the ``erp`` command
``run_labels``  the ``labels`` command (and the labels the export reads)
==============  ======================================================================

The names most users need are importable from here::

    from analysis.erp import dataset_epochs, erp_statistics, label_trials
"""

from .epochs import dataset_epochs, recording_epochs
from .labels import label_trials
from .run_erp import run_erp
from .run_labels import run_labels
from .stats import erp_statistics

__all__ = [
    "dataset_epochs",
    "erp_statistics",
    "label_trials",
    "recording_epochs",
    "run_erp",
    "run_labels",
]
