"""The paper's analytic results, derived and compared (``driveobs paper``)."""
