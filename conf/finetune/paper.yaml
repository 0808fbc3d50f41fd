# The paper's recipe (docs/method.md §3): start from the transferred weights with epsilon 0.5; nothing else.
prefill_frames: 0
