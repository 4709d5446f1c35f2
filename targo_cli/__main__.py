from targo.app import main

main()
