"""Stage 7, channels between rigs and apps: shape-name mappings (:mod:`.mapping`), Live Link Face CSV
(:mod:`.livelink`) and retargeting a take onto other face models (:mod:`.retargeter`).
"""
