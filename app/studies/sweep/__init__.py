"""`passivity-cbf sweep`: many runs (the same `RunSpec`/`execute` as `passivity-cbf run`) over axes of goals,
controllers, ε, control rates and pushes, on a local process pool or on Ray, streamed to `DIR/runs.jsonl`.

Rooms: `axes` (the runs a sweep's options describe), `store` (append, resume, Parquet export), `worker` (one
run to one row, in the worker process), `pool` (local processes) and `ray_pool` (Ray tasks), `report`
(the table and the worst runs), `command` (the CLI: progress, Ctrl-C, outputs).
"""
