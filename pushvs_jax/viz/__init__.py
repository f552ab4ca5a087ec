"""Figures: the house style (``style``), the paper's Figs. 5-8 (``paper``), sweep figures and tables
(``sweeps``, ``pushvs plot``), optimisation and sensitivity figures (``optimize``), videos of a
reproduce-paper run (``animate``, ``pushvs animate``).

Nothing here is imported by the simulation itself; matplotlib loads only when one of these modules is.
"""
