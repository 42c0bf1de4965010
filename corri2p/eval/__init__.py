"""Evaluation: the method-independent predictions file (pass one writes it), scoring it against
the frozen test pairs (pass two), and the scored results of a leaderboard folder (with outside
submissions) that the reporting layer (:mod:`corri2p.report`) turns into tables."""
