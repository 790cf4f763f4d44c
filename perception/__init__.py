"""Active Bayesian tactile perception (thesis chapters 3-6), pure numpy.

Start with :mod:`perception.dataset` (the data contract), :mod:`perception.model` (the measurement model),
:mod:`perception.bayes` (the :class:`~perception.bayes.Perceiver`), :mod:`perception.world` and
:mod:`perception.exploration` (the simulated environment and the stepwise loops),
:mod:`perception.strategies` (SMC1, SMC2, the forward model and its adaptation), :mod:`perception.infogain`
and :mod:`perception.experiments`. Plotting and the CLI live at the edge, in :mod:`perception.plotting` and
:mod:`perception.cli`. See ``docs/perception-library.md``.
"""
