# CSV files in the run folder (logs/), through TorchRL's CSVLogger: the default of uav_tl.training.LoggerConfig.
