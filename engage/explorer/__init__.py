"""Exploring one run by hand in JupyterLab: the learned model and the decisions at any moment.

- :mod:`engage.explorer.session` -- :class:`~engage.explorer.session.Explorer`: runs simulated
  on demand, the strategy kept after every day, the figure of any day and time of day;
- :mod:`engage.explorer.widget` -- its ipywidgets controls (notebook ``00-explore``).
"""
