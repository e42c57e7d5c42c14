# examples: filled in by the calibration slice
