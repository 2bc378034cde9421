"""Stage 6, measuring a solve: ground truth (:mod:`.ground_truth`, :mod:`.synth_video`), errors and
heat maps (:mod:`.evaluate`, :mod:`.metrics`, :mod:`.heatmap`), the per-frame quality report
(:mod:`.quality`) and every picture facecap draws (:mod:`.figures`).
"""
