"""Images: the transverse ultrasound tracker, longitudinal/camera segmentation, image readers and
writers, and synthetic frames with known truth."""
