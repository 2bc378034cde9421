"""Stage 6, measuring a solve: ground truth (:mod:`.ground_truth`, :mod:`.synth_video`), errors and
heat maps (:mod:`.evaluate`, :mod:`.metrics`, :mod:`.heatmap`), the per-frame quality report
(:mod:`.quality`), every picture facecap draws (:mod:`.figures`), and the benchmark with the real
detector in the loop: clips from real Live Link takes and per-shape scores (:mod:`.real_bench`),
textured scans rendered to photos (:mod:`.render_scan`) and MediaPipe's blendshape scores as a
peer (:mod:`.peer_scores`); the solved gaze against hand gaze labels of real footage
(:mod:`.gaze_labels`).
"""
