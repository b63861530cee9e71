"""Generated C99 for a drive controller (issue 11): the EKF step and the observability monitor.

Everything here is generated from the model's own expressions (the plans of
:mod:`driveobs.estimation.ekf` and :mod:`driveobs.monitor`), printed by :mod:`driveobs.codegen.cprint`:

- :mod:`driveobs.codegen.cprint`: the C99 expression printer (double or float, checked identifiers);
- :mod:`driveobs.codegen.component`: :class:`~driveobs.codegen.component.CComponent`, one generated header and
  source with its operation count and memory;
- :mod:`driveobs.codegen.ekf`: the EKF step;
- :mod:`driveobs.codegen.build`: compile and load generated code with the system C compiler (tests, benchmarks);
- :mod:`driveobs.codegen.ekf_binding`: the C EKF driven through ctypes (tests, benchmarks).
"""
