"""Operator policies: scripted laws (:mod:`.scripted`), trained SB3 models (:mod:`.trained`) and
open-loop force sequences (:mod:`.open_loop`).  Each maps an operator observation (or a batch)
to normalised forces in [-1, 1]^2."""
