"""Where a run's environments are stepped: the interface (:mod:`qntrpo.sampling.base`), the samplers
(Gymnasium in-process and in worker processes, EnvPool, Ray), the batch they return, and the choice of one
(:func:`qntrpo.sampling.backends.backend_for`)."""
