"""M-DDPG (thesis chapter 4): the modular agent (``agent``), how its modules start from stored ones
(``transfer``), the module repository (``repository``), the similarity that ranks stored modules
(``similarity``) and the probe that measures their zero-shot success (``probe``)."""
