"""The paper's experiments and the benchmarks around the product: not
part of the product API, and not imported by ``import jointsom``.

Needs the ``paper`` extra (``pip install jointsom[paper]``: matplotlib
for the figures, scikit-learn for the one-class SVM baseline).

- :mod:`jointsom.paper.experiments`: the headline experiment
  (``jointsom reproduce``) and the Figure 2 sweeps (``jointsom
  experiment``), run through :mod:`jointsom.executors`;
- :mod:`jointsom.paper.report`: the Figure 2 report and its claims;
- :mod:`jointsom.paper.figures`: the Figure 2 panels, region and
  recorded-motion plots;
- :mod:`jointsom.paper.baselines`: the methods the learned constraint is
  compared with;
- :mod:`jointsom.paper.compare`: ``jointsom compare``, on regions with
  exact ideals;
- :mod:`jointsom.paper.motion_eval`: ``jointsom evaluate-motion``,
  held-out recall against volume on recorded shoulders;
- :mod:`jointsom.paper.skeleton_eval`: ``jointsom evaluate-skeleton``,
  false flags and detection of impossible poses on whole rigs, against
  engine-style limits.
"""
