"""The small pieces every layer shares: content hashes, one-line user errors, checkpoint
reading and the training precision policy."""
