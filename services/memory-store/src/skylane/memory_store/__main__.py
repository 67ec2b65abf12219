from skylane.memory_store.service import main

raise SystemExit(main())
