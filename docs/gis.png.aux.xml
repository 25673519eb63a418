<PAMDataset>
  <SRS dataAxisToSRSAxisMapping="1,2">PROJCS["radsurf local frame: +proj=tmerc +lat_0=35.0844 +lon_0=-106.6504 +k=1 +x_0=0 +y_0=0 +datum=WGS84 +units=m +no_defs",GEOGCS["WGS 84",DATUM["WGS_1984",SPHEROID["WGS 84",6378137,298.257223563,AUTHORITY["EPSG","7030"]],AUTHORITY["EPSG","6326"]],PRIMEM["Greenwich",0],UNIT["degree",0.0174532925199433,AUTHORITY["EPSG","9122"]],AUTHORITY["EPSG","4326"]],PROJECTION["Transverse_Mercator"],PARAMETER["latitude_of_origin",35.0844],PARAMETER["central_meridian",-106.6504],PARAMETER["scale_factor",1],PARAMETER["false_easting",0],PARAMETER["false_northing",0],UNIT["metre",1,AUTHORITY["EPSG","9001"]],AXIS["Easting",EAST],AXIS["Northing",NORTH]]</SRS>
  <GeoTransform> -5.0000000000000000e+00,  1.6666666666666666e-01,  0.0000000000000000e+00,  1.0500000000000000e+02,  0.0000000000000000e+00, -1.6666666666666666e-01</GeoTransform>
  <Metadata domain="IMAGE_STRUCTURE">
    <MDI key="INTERLEAVE">PIXEL</MDI>
  </Metadata>
  <Metadata>
    <MDI key="AREA_OR_POINT">Area</MDI>
  </Metadata>
</PAMDataset>
