"""skylane.memory_store: Episodic vector memory for both tiers (SQLite + FAISS)."""
