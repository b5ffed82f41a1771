# logger=csv (the default): the run directory's CSV files only (every logger writes them too; resume and the plots read them).
name: csv
