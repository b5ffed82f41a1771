# The thesis as written: its prose and equations (Chapters 3-6; prose over pseudo-code, docs/architecture.md). Every default of algo/ and env/.
name: paper
