"""Campaigns: many pipeline runs on a distributed engine (dask.distributed).

- :mod:`.spec` — campaign specs (configs × backends × seeds × overrides) -> :class:`~.spec.Task` list
- :mod:`.tasks` — one task on a worker: a pipeline run into its own folder, atomically; its table row
- :mod:`.engine` — the dask client (embedded LocalCluster or a scheduler address), the table (Parquet + CSV)
- :mod:`.sweep` — ``fgnav sweep``: resumable campaigns; :mod:`.report` — the HTML campaign report
- :mod:`.montecarlo` — NEES/NIS consistency over N seeds with χ² bounds; :mod:`.tune` — ``fgnav tune`` (Optuna)

Nothing here is imported by ``fgnav --help``: the CLI imports this package only for ``sweep`` and ``tune``.
"""
