"""The session report: the paper's figures 7-11, the metrics and the fit of one session as one
self-contained HTML file (:mod:`app.report.html`), and a child's progress over several sessions
(:mod:`app.report.progress`). Figures are matplotlib on the Agg canvas: no display, no viser."""
