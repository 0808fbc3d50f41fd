# CSV and TensorBoard event files in the run folder (logs/).
backends: [csv, tensorboard]
