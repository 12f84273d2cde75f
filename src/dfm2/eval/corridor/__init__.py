"""The wheeled-robot corridor study: `dfm2 bench --suite corridor` (Table IV, dwa vs dwa+dfm2)."""
