"""Force/torque sensing: the virtual sensor of Lehmann et al., the tip load from an axial-force
recording (Rossa et al. §V-C), reading recordings, and synthetic recordings with known truth."""
