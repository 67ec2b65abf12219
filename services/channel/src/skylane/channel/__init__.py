"""skylane.channel: Radio links, associations, quotas and HAPS capacity: the network side of the world."""
