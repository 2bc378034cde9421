"""Stage 2, landmarks → head pose and a filtered face: Kalman filters on the points and the pose
(:mod:`.kalman`), PnP against the rig's landmark vertices (:mod:`.pose`), and the streaming tracker that
runs filter → PnP → joint refinement per frame (:mod:`.tracker`).
"""
