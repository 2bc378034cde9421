"""Stage 5, the actor-specific rig: from the take itself (:mod:`.calibration`, built on the joint
identity/pose/weight fit :mod:`.joint_fit` and the identity field :mod:`.identity`) or from a neutral scan
(:mod:`.scan`, :mod:`.scan_landmarks`, non-rigid ICP :mod:`.nricp`, :mod:`.deformation_transfer`);
:mod:`.scan_synthetic` makes known-answer scans for tests and benchmarks.
"""
