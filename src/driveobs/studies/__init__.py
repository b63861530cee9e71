"""The applications on top of the library: ``driveobs analyze`` of any model (:mod:`~driveobs.studies.analyze`),
the paper's analysis (:mod:`~driveobs.studies.paper`), the section-5 studies (scenario loading and
:mod:`~driveobs.studies.reproduce`), the section-6 analyses of recordings (:mod:`~driveobs.studies.estimate`),
observability maps (:mod:`~driveobs.studies.maps`) and bench-like recordings
(:mod:`~driveobs.studies.benchlike`)."""
