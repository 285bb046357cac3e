"""Studies of many runs: ``blf-tune``, ``blf-sweep``, ``blf-robustness``.

tune        an Optuna study over the gains under the t = 0, completion, margin and rotor
            constraints (and, with --robust, the same runs under timing faults)
sweep       Monte Carlo over N, random graphs, initial errors and gain sets on Dask
robustness  the asynchronous engine over a delay x loss x seed grid
harness     what the three share: options, the --out rule, the journal of finished
            runs (--resume), progress, Ctrl-C / SIGTERM, Dask as the one parallel backend

The top layer: may import every layer below (tools, engine, record, protocol, ...).
"""
