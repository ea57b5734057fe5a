"""The sandbox's task packages. Importing ``tasks`` registers their Gymnasium ids
(``LanguageTable-v0``, ``PutBlockInBowl-v0``), so ``import tasks; gym.make(...)`` works."""

from tasks import cliport, language_table  # noqa: F401  (each registers its Gymnasium id)
