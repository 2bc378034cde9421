"""Stage 4, the 3D spatial prior: its density (:mod:`.kde`, the paper's mean-shift KDE), the terms the
fit uses (:mod:`.terms`: KDE, Gaussian, ridge), training data from Live Link takes and rig actions
(:mod:`.training`) and from optical marker captures (:mod:`.markers`).
"""
