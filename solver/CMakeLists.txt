# solver: see issue 2
