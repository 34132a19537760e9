"""The pipeline between the service and the algorithms (Herholz et al. 2015).

:mod:`pipeline.run` runs the stages of :mod:`pipeline.stages` with the
options :mod:`pipeline.options` derives from a job's
:class:`pipeline.params.JobParams`, the mode decided once in
:mod:`pipeline.fabrication`; :mod:`pipeline.export` writes the artifacts.
"""
