# The thesis as written: its prose and equations (Chapters 3-6, design.md's rule). Every default of algo/ and env/.
name: paper
