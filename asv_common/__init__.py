"""The shared leaf package: the vocabulary every side speaks; imports nothing of ours."""
