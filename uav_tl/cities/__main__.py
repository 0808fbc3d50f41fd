from uav_tl.cli.cities import main

main()
