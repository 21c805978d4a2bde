"""Pieces shared by the models: flow matching, sliced Wasserstein distance, attention masks."""
