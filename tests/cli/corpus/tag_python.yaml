vehicle: !!python/name:os.system
duration: 1
