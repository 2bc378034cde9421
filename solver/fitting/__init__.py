"""Stage 3, the bounded blendshape fit: the reprojection energy and its Gauss–Newton solve
(:mod:`.fit`) on top of the box-constrained quadratic programme (:mod:`.box_qp`).
"""
