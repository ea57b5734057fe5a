"""SlotDiT agents in the loop: observers that turn observations into slots, the closed-loop
(LanguageTable) and open-loop (CLIPort) SlotDiT agent, the GT-slots upper bound, and the
entry-point factories that build them from shipped checkpoints."""
