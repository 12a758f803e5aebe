"""M-DDPG (thesis chapter 4): the modular agent, its module repository, similarity and transfer."""
