"""Parameter studies: a study file expanded into validated scenes, run on Dask, summarised per run
(`spec` the file, `worker` one run, `cluster` the Dask cluster, `schedule` the study, `table`
the summary, `results` the tracked record of each finished run)."""

from .cluster import machine_cores, open_client  # noqa: F401
from .schedule import StudyResult, run_study  # noqa: F401
from .spec import (BATCH_WORKERS, CLUSTER_KINDS, CLUSTER_RULES, DEFAULT_ROOT, ClusterSpec,  # noqa: F401
                   Study, StudyError, StudyInterrupted, StudyRun, load_study, run_id, selected)
from .results import records_table, results_dir, study_records, update_records  # noqa: F401
from .table import summary_table, write_summary  # noqa: F401
from .worker import GuardedProfile, execute_run, record_outcome, stop_runs  # noqa: F401
