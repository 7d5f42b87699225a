"""Training: RecurrentPPO (:mod:`.train`), the DAgger warm start (:mod:`.imitation`), their
configs and resumable state, and shipping a run's best actor (:mod:`.ship`)."""
