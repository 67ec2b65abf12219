"""skylane.cognition: policy backends, prompts and the memory interface shared by the UAV and HAPS tiers."""
