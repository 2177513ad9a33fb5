"""`rrtrack batch`: many recordings, and long ones cut in time segments, on Dask workers.

* `inputs`: what the command's INPUT arguments name (files, folders, globs, list files).
* `job`: one recording's run on a worker, written beside its final folder and moved in place
  when complete; what makes an output finished and still current (input hash, config, version).
* `engine`: the Dask client (a local cluster or `--scheduler`), tasks, retries, progress.
* `split`: time segments of one recording with a warm-up, and the join of their tracks.
* `report`: OUTDIR/batch.csv and the plots beside it.
"""
