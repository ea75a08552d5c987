"""Offline replay and validation of finray bags (``finray-replay``; docs/replay.md).

- :mod:`.reader`: open a bag (sqlite3/mcap) with clear :class:`~.errors.ReplayError`\\ s;
- :mod:`.analysis`: streams, alignment, estimator reruns per fidelity, Table VI, force, speed;
- :mod:`.report`: Markdown + JSON + PNG plots; :mod:`.writebag`: the bag with model topics added;
- :mod:`.synthetic`: bags of known truth from the FREM statics (tests, benchmark);
- :mod:`.cli`: the ``finray-replay`` command.

Submodules are imported on use (this package stays light: the recorder and the bag types import
:mod:`.errors` from here).
"""
