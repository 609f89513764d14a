"""Offline reinforcement learning on logged rewards: fitted Q iteration (naive offline DQN),
discrete CQL and discrete BCQ on one Q-network module, and filtered behavioral cloning."""
