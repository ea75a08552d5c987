"""FREM model of the Fin Ray finger (statics, dynamics, scenes), the live model node, bring-up and rosbags replay validation."""
