"""EEG decoders: the HMM thought decoder and the EOG eye-movement decoder (numpy and scipy only; never mujoco).

Modules, one job each:

* ``channels``   EPOC channel labels (in headset order), the EOG channels, metric names.
* ``errors``     ValueError subclasses for bad input (RecordingError, CalibrationError, ModelError).
* ``hmm``        Gaussian HMM: scaled Baum-Welch (``fit_hmm``) and the causal ``HMMFilter``.
* ``thoughts``   calibration checks, the state-to-thought rule, ``ThoughtModel``, ``ThoughtDecoder``.
* ``hmm_io``     thought models as versioned JSON.
* ``eog``        ``PaperEOGDecoder`` (Algorithms 1 and 2) and ``RobustEOGDecoder`` (default), streaming.
* ``synthetic``  ``SyntheticEEG`` and ``SyntheticMetrics``: incremental, seeded, with ground truth.
* ``recordings`` CSV and EDF readers/writers with validation.
* ``scoring``    eye-movement F1 and blink rejection, thought accuracy.

Every decoder is a streaming object with explicit state: ``push(chunk)`` returns what the
chunk revealed, and a recording pushed in chunks of any size gives exactly the result of
one big push.
"""
