# The robust controller (docs/control.md, "Identification and robustness"; issue #13): the
# identified load and friction fed forward, the flow disturbance observer, the gains scheduled
# on the softest expected oil. benchmarks/robustness.py measures exactly this file against
# plants that differ from the model (mass, centre of mass, bulk modulus, valve gain and offset,
# supply, friction). Off in the default until it has run on the machine (docs/decisions.md).
# Everything else is config/default.yaml's.
#   motiond run --config config/robust.yaml
control:
  identification: true            # (default) estimate the load online
  identified_load: true           # (default) the accepted estimate in the feed-forward and schedule
  friction_feedforward: true      # the identified Coulomb friction in the force feed-forward
  flow_observer: true             # flow disturbance observer on continuity (eq. 4.84)
  observer_filter_hz: 10.0        # Hz (the default's)
  design_bulk_modulus_mpa: 450.0  # schedule K_v and G on this bulk modulus (the softest oil)
