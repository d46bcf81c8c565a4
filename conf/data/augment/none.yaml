# No augmentation: the training frames as recorded (the default).
enabled: false
