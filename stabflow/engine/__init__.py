"""The engine: what runs a pipeline on a video.

:mod:`~stabflow.engine.pipeline` holds the public :class:`~stabflow.engine.pipeline.Pipeline`;
:mod:`~stabflow.engine.chain` the stages of one run and the per-frame calls into them (the one
loop the runner, the tests, the bench and the docs share), with the analysis step in
:mod:`~stabflow.engine.analysis`; :mod:`~stabflow.engine.run` one run's passes;
:mod:`~stabflow.engine.pump` and :mod:`~stabflow.engine.encoder` its threads and queues;
:mod:`~stabflow.engine.budget` the memory they may hold; :mod:`~stabflow.engine.threads` how
they share the cores; :mod:`~stabflow.engine.progress` what they count.
"""
