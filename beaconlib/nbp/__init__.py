"""Seed 000: beacon placement and channel assignment learned jointly with a neural
localizer: the softmax beacon layer (``beacon_layer``), its annealing and regulariser
schedules (``schedules``), the localizer network (``localizer``), the training loop
(``training``) and a localization run from a spec (``run``)."""
