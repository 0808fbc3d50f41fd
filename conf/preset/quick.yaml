# The README's main job: the paper's protocol on the twins of its cities, on the twin task (the
# training runs' default: the UAV plans on the operator's prior and flies the ray-traced truth), in
# under 30 minutes on 2 CPU cores. Runs stop at convergence; the budgets are uav-tl's (BUDGETS in
# uav_tl/training/config.py, PresetConfig's defaults). To fit, each new city is fine-tuned only from
# the models selection and naive transfer pick and from M_G (sources: decided; the full source x
# target matrix is the transfer benchmark), with 3 seeds, and CL folds with cl=quick's rounds. The
# generalist (one mapping learner over the four library cities) is trained and fine-tuned in each
# new city: the report's generalist row. The real-geometry experiment is preset=real.
defaults:
  - /cl@cl: quick  # the one quick continual-learning setting (conf/cl/quick.yaml)
  - _self_
name: quick
library_seeds: [0]
sources: decided
run_overrides: []
cl_seed: 0
experiments:
  paper:
    title: "The paper's cities (statistical twins on ray-traced maps)"
    library: [birmingham, manchester, london, rosslyn]
    mg_city: synthetic_average
    new_cities: [york, ottawa, beijing]
    seeds: [0, 1, 2]
    continual: true
    generalist: true
