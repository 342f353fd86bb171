"""Training operators with stable-baselines3: the run's settings (:mod:`.config`), the envs as SB3
VecEnvs (:mod:`.adapters`), the evaluation callback (:mod:`.callbacks`), the runs and their
files (:mod:`.run`) and the command line (:mod:`.cli`).  Importing this package imports nothing
heavy; :mod:`.adapters`, :mod:`.callbacks` and a run import stable-baselines3 and torch."""
