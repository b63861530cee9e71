"""What a person reads: figures (one figure layer), the figures a scenario names, plot thinning, RMS/max
metrics and LaTeX formatting of the results (:mod:`driveobs.report.figures`, :mod:`~driveobs.report.figspec`,
:mod:`~driveobs.report.plots`, :mod:`~driveobs.report.metrics`, :mod:`~driveobs.report.latex`)."""
