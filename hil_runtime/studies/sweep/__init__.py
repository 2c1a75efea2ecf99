"""`hil sweep`: a parameter sweep of lockstep runs on Dask.

``design`` reads a sweep file (``configs/sweeps/*.yaml``) into cases, ``keys`` checks and sets the
dotted scenario keys, ``runner`` runs the cases on a Dask cluster (local or ``--scheduler``; ``cluster``:
the client, lost workers, no worker) into one table (``table.csv`` as rows arrive, ``table.parquet`` at
the end), ``table`` writes and reads it, ``plots`` draws a metric over one swept key (lines) or two
(heatmaps).
"""
